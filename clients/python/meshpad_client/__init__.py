"""A client of the MeshPad orchestrator (``meshpad.v1.Orchestrator``).

Every call is stateless: a mesh travels in the request and each result carries the new mesh
and the sketch regenerated from it, which is the old sketch of the next edit. Meshes are
numpy arrays (``Mesh.vertices`` float32 ``(N, 3)``, ``Mesh.faces`` int64 ``(M, 3)``);
sketches are PNG bytes, paths or uint8 image arrays.

:class:`MeshPad` blocks, :class:`AsyncMeshPad` (in ``meshpad_client.aio``) awaits;
:class:`Retry` retries what the server asks to retry. ``generate_stream`` and ``edit_stream``
yield :class:`Partial` meshes of the leading candidate as faces are generated, then the
:class:`Result`. The protobuf and gRPC modules are
``pb``, ``pb_grpc`` and ``types_pb2`` (generated, committed under ``_gen``).
"""

from __future__ import annotations

from ._proto import pb, pb_grpc, types_pb2
from .aio import AsyncMeshPad
from .client import MeshPad
from .errors import MeshPadError
from .images import PNG_SIGNATURE, SketchLike, decode_png, encode_png
from .mesh import ImportResult, Mesh, Result
from .retry import Retry
from .stream import Partial
from .views import DEFAULT_VIEW, NAMED_VIEWS, ViewLike

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_VIEW",
    "NAMED_VIEWS",
    "PNG_SIGNATURE",
    "AsyncMeshPad",
    "ImportResult",
    "Mesh",
    "MeshPad",
    "MeshPadError",
    "Partial",
    "Result",
    "Retry",
    "SketchLike",
    "ViewLike",
    "decode_png",
    "encode_png",
    "pb",
    "pb_grpc",
    "types_pb2",
]
