"""MeshPad for Blender: generate a low-poly mesh from a sketch, render an object's sketch,
and edit the object in place by erasing and drawing on that sketch.

The add-on talks to a MeshPad orchestrator over gRPC through the ``meshpad_client`` package,
which the add-on's zip carries with its dependencies (grpcio, protobuf) in ``_vendor``
(Blender's Python has no grpcio). It needs no numpy, which some Blenders lack (Debian's):
meshes go through flat ``array`` buffers and the client's numpy-free wire layer. Operators: ``meshpad.generate``,
``meshpad.render_sketch`` and ``meshpad.edit``; a panel in the 3D view's sidebar (N) tab
"MeshPad" drives them.
"""

bl_info = {
    "name": "MeshPad",
    "author": "MeshPad",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D View > Sidebar (N) > MeshPad",
    "description": "Low-poly meshes from sketches, edited by erasing and drawing strokes",
    "category": "Mesh",
}

from . import operators, preferences, ui  # noqa: E402  (bl_info first, as Blender reads it)

_MODULES = (preferences, operators, ui)


def register() -> None:
    for m in _MODULES:
        m.register()


def unregister() -> None:
    for m in reversed(_MODULES):
        m.unregister()
