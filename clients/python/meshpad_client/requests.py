"""Requests built from the client's arguments, shared by the blocking and asyncio clients."""

from __future__ import annotations

from typing import Optional

from . import views
from ._proto import pb, types_pb2
from .images import SketchLike, sketch_bytes
from .mesh import Mesh
from .wire import sampling

_KINDS = {
    "drawing": types_pb2.SKETCH_KIND_DRAWING,
    "image": types_pb2.SKETCH_KIND_IMAGE,
}


def generate(
    sketch: SketchLike,
    view: views.ViewLike,
    seed: int,
    candidates: Optional[int],
    max_faces: Optional[int],
    kind: str,
    sources: "str | None" = None,
) -> pb.GenerateRequest:
    """A GenerateRequest."""
    if kind not in _KINDS:
        raise ValueError(f"kind is 'drawing' or 'image', not {kind!r}")
    return pb.GenerateRequest(
        sketch=types_pb2.Sketch(
            png=sketch_bytes(sketch), view=views.to_proto(view), kind=_KINDS[kind]
        ),
        sampling=sampling(seed, candidates, max_faces, sources),
    )


def edit(
    mesh: Mesh,
    view: views.ViewLike,
    new: SketchLike,
    old: Optional[SketchLike],
    seed: int,
    candidates: Optional[int],
    max_faces: Optional[int],
    sources: "str | None" = None,
) -> pb.EditRequest:
    """An EditRequest; no ``old`` means the mesh's own sketch in ``view``."""
    return pb.EditRequest(
        mesh=mesh.to_proto(),
        view=views.to_proto(view),
        old_sketch=b"" if old is None else sketch_bytes(old),
        new_sketch=sketch_bytes(new),
        sampling=sampling(seed, candidates, max_faces, sources),
    )


def import_file(data: bytes, fmt: str, view: views.ViewLike) -> pb.ImportRequest:
    """An ImportRequest."""
    return pb.ImportRequest(data=data, format=fmt, view=views.to_proto(view))


def render_sketch(mesh: Mesh, view: views.ViewLike) -> pb.RenderSketchRequest:
    """A RenderSketchRequest."""
    return pb.RenderSketchRequest(mesh=mesh.to_proto(), view=views.to_proto(view))
