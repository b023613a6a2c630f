"""A client of the MeshPad orchestrator (``meshpad.v1.Orchestrator``).

Every call is stateless: a mesh travels in the request and each result carries the new mesh
and the sketch regenerated from it, which is the old sketch of the next edit. Meshes are
numpy arrays (``Mesh.vertices`` float32 ``(N, 3)``, ``Mesh.faces`` int64 ``(M, 3)``);
sketches are PNG bytes, paths or uint8 image arrays.

:class:`MeshPad` blocks, :class:`AsyncMeshPad` (in ``meshpad_client.aio``) awaits;
:class:`Retry` retries what the server asks to retry. ``generate_stream`` and ``edit_stream``
yield :class:`Partial` meshes of the leading candidate as faces are generated, then the
:class:`Result`, whose ``source`` and ``library_item`` say whether the model made the new
geometry or it is a library item fitted to the sketch (``sources=`` picks which may be
used). The protobuf and gRPC modules are ``pb``, ``pb_grpc`` and ``types_pb2`` (generated,
committed under ``_gen``).

Without numpy only the wire layer imports (``pb``, ``pb_grpc``, ``types_pb2``,
:class:`MeshPadError`, :class:`Retry`, the views and ``meshpad_client.wire``), as the Blender
add-on uses it; the rest raises an ImportError that says so.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional

from ._proto import pb, pb_grpc, types_pb2
from .errors import MeshPadError
from .retry import Retry
from .views import DEFAULT_VIEW, NAMED_VIEWS, ViewLike
from .wire import SOURCES, LibraryItem

# Everything above imports without numpy (the Blender add-on's case: Debian's Blender has
# none); the meshes, sketches and clients below need it, as pip installs it.
_NO_NUMPY: Optional[ImportError]
try:
    import numpy as _numpy  # noqa: F401
except ImportError as _e:
    _NO_NUMPY = _e
else:
    _NO_NUMPY = None

if TYPE_CHECKING or _NO_NUMPY is None:
    from .aio import AsyncMeshPad
    from .client import MeshPad
    from .images import PNG_SIGNATURE, SketchLike, decode_png, encode_png
    from .mesh import ImportResult, Mesh, Result
    from .stream import Partial

_NEED_NUMPY = {
    "AsyncMeshPad",
    "ImportResult",
    "Mesh",
    "MeshPad",
    "PNG_SIGNATURE",
    "Partial",
    "Result",
    "SketchLike",
    "decode_png",
    "encode_png",
}

if not TYPE_CHECKING:

    def __getattr__(name: str) -> object:
        # Reached only for names not set above: without numpy, say why they are missing.
        if name in _NEED_NUMPY and _NO_NUMPY is not None:
            raise ImportError(
                f"meshpad_client.{name} needs numpy, which does not import here "
                f"({_NO_NUMPY}): pip install numpy"
            )
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__version__ = "0.1.0"

__all__ = [
    "DEFAULT_VIEW",
    "NAMED_VIEWS",
    "PNG_SIGNATURE",
    "SOURCES",
    "AsyncMeshPad",
    "ImportResult",
    "LibraryItem",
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
