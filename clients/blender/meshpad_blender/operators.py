"""The operators: ``meshpad.generate``, ``meshpad.render_sketch`` and ``meshpad.edit``.

Each prepares its request on the main thread (files read, the active object's mesh taken),
makes the call, and applies the result on the main thread (Blender's data may only be
touched there). From a script (``bpy.ops.meshpad.generate(...)``) and in background mode the
call blocks; from the UI (invoke) it runs on a worker thread while a modal operator shows
progress in the status bar and keeps Blender responsive, and Esc stops waiting (the channel
is closed, which cancels the call). A failure is reported with the server's message (a
script gets it as the RuntimeError bpy.ops raises), never as a traceback.

``generate`` and ``edit`` take ``sources`` (both, model or library: where the new geometry
may come from); the result's source and library item (path, SHA-256, licence, index) are
kept on the object as ``meshpad_source`` and ``meshpad_library_*``, which the panel shows.
The calls go through ``remote`` (no numpy needed).

No ``from __future__ import annotations`` here: Blender reads the property annotations as
objects.
"""

import sys
import threading
import time
from typing import Any, Callable, Optional

import bpy

from . import deps, mesh_io, preferences, remote, sketches

VIEWS = [
    ("top-left", "Top left", "Azimuth -90, elevation 30"),
    ("top-front-left", "Top front left", "Azimuth -45, elevation 30"),
    ("top-front", "Top front", "Azimuth 0, elevation 30"),
    ("top-front-right", "Top front right", "Azimuth 45, elevation 30"),
    ("top-right", "Top right", "Azimuth 90, elevation 30"),
]
DEFAULT_VIEW = "top-front-left"
# The deletion model refuses meshes longer than its sequence, which the server's shipped
# face budget allows; a generated mesh is edited next, so the add-on asks for fewer.
DEFAULT_MAX_FACES = 200
# Where a generation's candidates may come from (meshpad_client's ``sources``).
SOURCES = [
    ("both", "Model and library", "The model's candidates and the library's items, reranked together"),
    ("model", "Model", "The addition model's candidates only"),
    ("library", "Library", "The library's items fitted to the sketch only (no decoding)"),
]
DEFAULT_SOURCES = "model"
# How the panel names a result's source ("": nothing generated, or the server does not say).
SOURCE_LABELS = {
    "model": "the model",
    "library": "a library item",
    "library-edit": "a library item, edited by the model",
    "": "nothing generated",
}


def image_name(obj_name: str) -> str:
    """The Blender image that shows an object's latest sketch."""
    return f"MeshPad {obj_name}"


class _Failure(Exception):
    """What went wrong, in words for a report."""


def _message(e: BaseException) -> str:
    """A report's text: the server's code and message, or what was wrong here."""
    client = sys.modules.get("meshpad_client")
    if client is not None and isinstance(e, client.MeshPadError):
        return f"MeshPad server: {e}"
    if isinstance(e, (ValueError, deps.MissingDependency, _Failure)):
        return str(e)
    return f"{type(e).__name__}: {e}"


def _sampling(op: Any) -> dict[str, Any]:
    return {
        "seed": op.seed,
        "candidates": op.candidates or None,
        "max_faces": op.max_faces or None,
        "sources": op.sources,
    }


def _sources_prop() -> Any:
    return bpy.props.EnumProperty(
        name="Sources",
        items=SOURCES,
        default=DEFAULT_SOURCES,
        description="Where the new geometry may come from",
    )


def _record_source(obj: Any, result: Any) -> str:
    """Keeps the result's source and library item on the object (the panel shows them) and
    returns the report's words for them ("" when nothing was generated)."""
    obj["meshpad_source"] = result.source or ""
    item = result.library_item
    for key in ("path", "sha256", "licence", "index"):
        name = f"meshpad_library_{key}"
        if item is not None:
            obj[name] = getattr(item, key)
        elif name in obj:
            del obj[name]
    if not result.source:
        return ""
    words = f"; from {SOURCE_LABELS.get(result.source, result.source)}"
    if item is not None:
        licence = f"licence {item.licence}" if item.licence else "no licence given"
        words += f": {item.path} ({licence})"
    return words


class _Call:
    """A call on a worker thread; ``done`` once it has a result or an error."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.result: Any = None
        self.error: Optional[BaseException] = None
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(fn,), daemon=True)
        self._thread.start()

    def _run(self, fn: Callable[[], Any]) -> None:
        try:
            self.result = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the main thread as is
            self.error = e
        finally:
            self.done.set()


class _MeshPadOperator:
    """What the three operators share: the blocking and the modal way of making the call.

    Each operator mixing it in defines two methods:

    - ``prepare(context) -> Callable[[client], result]`` reads the inputs (main thread) and
      returns the call to make with a client (any thread);
    - ``apply(context, result) -> str`` puts the result into Blender (main thread) and returns
      the report's text.
    """

    bl_options = {"REGISTER", "UNDO"}
    # What the status bar says while waiting.
    doing = "working"

    def _client(self, context: bpy.types.Context) -> Any:
        return remote.Client(preferences.server(context), preferences.timeout(context))

    def _fail(self, e: BaseException) -> set[str]:
        self.report({"ERROR"}, _message(e))
        return {"CANCELLED"}

    def _finish(self, context: bpy.types.Context, result: Any) -> set[str]:
        try:
            self.report({"INFO"}, self.apply(context, result))
        except Exception as e:  # noqa: BLE001 - reported, not raised
            return self._fail(e)
        return {"FINISHED"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            call = self.prepare(context)
            client = self._client(context)
            try:
                result = call(client)
            finally:
                client.close()
        except Exception as e:  # noqa: BLE001 - reported, not raised
            return self._fail(e)
        return self._finish(context, result)

    def invoke(self, context: bpy.types.Context, event: Any) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            call = self.prepare(context)
            self._mp = self._client(context)
        except Exception as e:  # noqa: BLE001 - reported, not raised
            return self._fail(e)
        mp = self._mp
        self._call = _Call(lambda: call(mp))
        self._start = time.monotonic()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def _status(self, context: bpy.types.Context) -> None:
        waited = time.monotonic() - self._start
        text = f"MeshPad: {self.doing} at {preferences.server(context)}, {waited:.0f} s (Esc stops waiting)"
        if context.workspace is not None:
            context.workspace.status_text_set(text)
        # The server does not report progress: the cursor's counter shows it is alive.
        context.window_manager.progress_update(int(waited * 10) % 100)

    def _end(self, context: bpy.types.Context) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        self._mp.close()

    def modal(self, context: bpy.types.Context, event: Any) -> set[str]:
        if event.type == "ESC":
            self._end(context)
            self.report({"WARNING"}, f"MeshPad: stopped waiting ({self.doing})")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not self._call.done.is_set():
            self._status(context)
            return {"PASS_THROUGH"}
        self._end(context)
        if self._call.error is not None:
            return self._fail(self._call.error)
        return self._finish(context, self._call.result)


def _active_mesh(context: bpy.types.Context) -> Any:
    obj = context.active_object
    if obj is None or obj.type != "MESH":
        raise _Failure("MeshPad: the active object must be a mesh")
    return obj


def _mesh_of(obj: Any) -> Any:
    """The MeshPad mesh of a Blender object's mesh data."""
    positions, indices = mesh_io.read(obj.data)
    if len(indices) == 0:
        raise _Failure(f"MeshPad: {obj.name} has no faces")
    return remote.Mesh(positions, indices)


def _show_sketch(op: Any, obj_name: str, png: bytes) -> str:
    out = sketches.out_path(op.sketch_out, obj_name)
    sketches.write(out, png)
    sketches.show(out, image_name(obj_name))
    return out


class MESHPAD_OT_generate(_MeshPadOperator, bpy.types.Operator):
    """A new mesh object from a sketch or photo (PNG), made the active object"""

    bl_idname = "meshpad.generate"
    bl_label = "MeshPad: Generate"
    doing = "generating"

    filepath: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Sketch", description="PNG line drawing (or photo) to generate from", subtype="FILE_PATH"
    )
    view: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="View", items=VIEWS, default=DEFAULT_VIEW, description="The view the sketch is drawn in"
    )
    kind: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="Kind",
        items=[
            ("drawing", "Drawing", "A line drawing on white"),
            ("image", "Photo", "A photo or render: its edges become the strokes"),
        ],
        default="drawing",
    )
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)  # type: ignore[valid-type]
    candidates: bpy.props.IntProperty(  # type: ignore[valid-type]
        name="Candidates", default=0, min=0, description="Sampled and reranked (0: the server's recipe)"
    )
    max_faces: bpy.props.IntProperty(  # type: ignore[valid-type]
        name="Max faces", default=DEFAULT_MAX_FACES, min=0, max=4096,
        description="Most faces to add (0: the server's recipe, which may be too many to edit)",
    )
    sources: _sources_prop()  # type: ignore[valid-type]
    object_name: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Name", default="MeshPad", description="Name of the new object"
    )
    sketch_out: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Sketch out", subtype="FILE_PATH",
        description="Where the regenerated sketch goes (empty: Blender's temp folder)",
    )

    def prepare(self, context: bpy.types.Context) -> Callable[[Any], Any]:
        png = sketches.read(self.filepath, "sketch")
        view, kind, sampling = self.view, self.kind, _sampling(self)
        return lambda mp: mp.generate(png, view, kind=kind, **sampling)

    def apply(self, context: bpy.types.Context, result: Any) -> str:
        mesh = bpy.data.meshes.new(self.object_name)
        mesh_io.write(mesh, result.mesh.positions, result.mesh.indices)
        obj = bpy.data.objects.new(self.object_name, mesh)
        context.collection.objects.link(obj)
        obj.location = context.scene.cursor.location
        for o in context.view_layer.objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        obj["meshpad_view"] = self.view
        source = _record_source(obj, result)
        out = _show_sketch(self, obj.name, result.sketch)
        return (
            f"MeshPad: {obj.name} with {result.mesh.num_faces} faces{source}; "
            f"its sketch is {out}"
        )


class MESHPAD_OT_render_sketch(_MeshPadOperator, bpy.types.Operator):
    """The active object's sketch in a view, written to a PNG to erase or draw on"""

    bl_idname = "meshpad.render_sketch"
    bl_label = "MeshPad: Render sketch"
    bl_options = {"REGISTER"}
    doing = "rendering the sketch"

    filepath: bpy.props.StringProperty(name="PNG", subtype="FILE_PATH")  # type: ignore[valid-type]
    view: bpy.props.EnumProperty(name="View", items=VIEWS, default=DEFAULT_VIEW)  # type: ignore[valid-type]

    def prepare(self, context: bpy.types.Context) -> Callable[[Any], Any]:
        if not self.filepath:
            raise _Failure("MeshPad: no file to write the sketch to")
        obj = _active_mesh(context)
        self._obj = obj.name
        mesh, view = _mesh_of(obj), self.view
        return lambda mp: mp.render_sketch(mesh, view)

    def apply(self, context: bpy.types.Context, result: Any) -> str:
        out = sketches.path(self.filepath)
        sketches.write(out, result)
        sketches.show(out, image_name(self._obj))
        return f"MeshPad: the sketch of {self._obj} is {out}"


class MESHPAD_OT_edit(_MeshPadOperator, bpy.types.Operator):
    """The active object edited in place by the strokes erased and drawn between two sketches"""

    bl_idname = "meshpad.edit"
    bl_label = "MeshPad: Edit"
    doing = "editing"

    old: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Old sketch", subtype="FILE_PATH",
        description="The sketch before the edit (empty: the object's own sketch in the view)",
    )
    new: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="New sketch", subtype="FILE_PATH",
        description="The sketch after the edit: erased strokes delete faces, new ones add",
    )
    view: bpy.props.EnumProperty(name="View", items=VIEWS, default=DEFAULT_VIEW)  # type: ignore[valid-type]
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)  # type: ignore[valid-type]
    candidates: bpy.props.IntProperty(name="Candidates", default=0, min=0)  # type: ignore[valid-type]
    max_faces: bpy.props.IntProperty(  # type: ignore[valid-type]
        name="Max faces", default=DEFAULT_MAX_FACES, min=0, max=4096
    )
    sources: _sources_prop()  # type: ignore[valid-type]
    sketch_out: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Sketch out", subtype="FILE_PATH",
        description="Where the regenerated sketch goes (empty: Blender's temp folder)",
    )

    def prepare(self, context: bpy.types.Context) -> Callable[[Any], Any]:
        obj = _active_mesh(context)
        self._obj = obj.name
        new = sketches.read(self.new, "new sketch")
        old = sketches.read(self.old, "old sketch") if self.old else None
        mesh, view, sampling = _mesh_of(obj), self.view, _sampling(self)
        return lambda mp: mp.edit(mesh, new, old, view, **sampling)

    def apply(self, context: bpy.types.Context, result: Any) -> str:
        obj = bpy.data.objects.get(self._obj)
        if obj is None or obj.type != "MESH":
            raise _Failure(f"MeshPad: {self._obj} is gone")
        # The same mesh datablock, refilled: the object's transform, name and materials (and
        # any other object sharing the data) stay.
        mesh_io.write(obj.data, result.mesh.positions, result.mesh.indices)
        obj["meshpad_view"] = self.view
        obj["meshpad_kept_faces"] = int(result.kept_faces)
        source = _record_source(obj, result)
        out = _show_sketch(self, obj.name, result.sketch)
        return (
            f"MeshPad: {obj.name} kept {result.kept_faces} faces, removed "
            f"{len(result.removed_faces)}, now {result.mesh.num_faces}{source}; "
            f"its sketch is {out}"
        )


CLASSES = (MESHPAD_OT_generate, MESHPAD_OT_render_sketch, MESHPAD_OT_edit)


def register() -> None:
    for c in CLASSES:
        bpy.utils.register_class(c)


def unregister() -> None:
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
