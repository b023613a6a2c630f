"""Meshes and results as numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._proto import types_pb2
from .images import decode_png
from .wire import LibraryItem, source_name

_MAX_INDEX = 2**32 - 1


class Mesh:
    """A triangle mesh in the client's frame.

    ``vertices`` is float32 ``(N, 3)``, ``faces`` int64 ``(M, 3)`` (indices into
    ``vertices``). Any array-like of those shapes is accepted; positions travel as float32,
    so what comes back from the server is bit for bit what it holds.
    """

    __slots__ = ("vertices", "faces")

    def __init__(self, vertices: ArrayLike, faces: ArrayLike) -> None:
        v = np.ascontiguousarray(vertices, dtype=np.float32)
        f = np.asarray(faces)
        if v.size == 0:
            v = v.reshape(0, 3)
        if f.size == 0:
            f = f.reshape(0, 3).astype(np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices must be (N, 3), not {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"faces must be (M, 3), not {f.shape}")
        if f.size and not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must hold integers, not {f.dtype}")
        f = np.ascontiguousarray(f, dtype=np.int64)
        if f.size and (f.min() < 0 or f.max() > _MAX_INDEX):
            raise ValueError("a face index is negative or above 2**32 - 1")
        self.vertices: NDArray[np.float32] = v
        self.faces: NDArray[np.int64] = f

    @property
    def num_vertices(self) -> int:
        """Number of vertices."""
        return int(self.vertices.shape[0])

    @property
    def num_faces(self) -> int:
        """Number of triangles."""
        return int(self.faces.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Mesh):
            return NotImplemented
        return bool(
            np.array_equal(self.vertices, other.vertices)
            and np.array_equal(self.faces, other.faces)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable arrays

    def __repr__(self) -> str:
        return f"Mesh({self.num_vertices} vertices, {self.num_faces} faces)"

    def to_proto(self) -> types_pb2.Mesh:
        """The wire form: packed x, y, z and three indices per face."""
        return types_pb2.Mesh(
            positions=self.vertices.ravel().tolist(), indices=self.faces.ravel().tolist()
        )

    @classmethod
    def from_proto(cls, m: types_pb2.Mesh) -> Mesh:
        """A mesh from its wire form."""
        return cls(
            np.array(m.positions, dtype=np.float32).reshape(-1, 3),
            np.array(m.indices, dtype=np.int64).reshape(-1, 3),
        )


@dataclass
class Result:
    """What Generate and Edit return; ``raw`` is the full ``EditResult`` for everything else
    (stats, timings, vertex deletion probabilities)."""

    mesh: Mesh
    # The sketch regenerated from ``mesh`` in the request's view (PNG): the old sketch of the
    # next edit.
    sketch: bytes = field(repr=False)
    # The request's remaining faces come first in ``mesh``, unchanged and in order.
    kept_faces: int
    # Indices (into the request's faces) of the faces the edit removed.
    removed_faces: NDArray[np.int64] = field(repr=False)
    # For each vertex of the request's mesh, its index in ``mesh``, or -1 where removed.
    vertex_map: NDArray[np.int64] = field(repr=False)
    raw: types_pb2.EditResult = field(repr=False)
    # Where the new geometry came from: "model" (the addition model), "library" (a library
    # item fitted to the sketch), "library-edit" (such an item, edited by the models), or
    # None when nothing was generated (or the server does not say).
    source: Optional[str] = None
    # The library item the result was made from (source "library" or "library-edit").
    library_item: Optional[LibraryItem] = None

    def sketch_image(self) -> NDArray[np.uint8]:
        """The regenerated sketch as an RGB uint8 array ``(H, W, 3)`` (needs Pillow)."""
        return decode_png(self.sketch)

    @classmethod
    def from_proto(cls, r: types_pb2.EditResult) -> Result:
        """A result from its wire form."""
        return cls(
            mesh=Mesh.from_proto(r.mesh),
            sketch=r.sketch.png,
            kept_faces=r.kept_faces,
            removed_faces=np.array(r.removed_faces, dtype=np.int64),
            vertex_map=np.array(r.vertex_map, dtype=np.int64),
            raw=r,
            source=source_name(r.source),
            library_item=LibraryItem.from_result(r),
        )


@dataclass
class ImportResult:
    """What Import returns."""

    mesh: Mesh
    # The mesh's sketch in the request's view (PNG).
    sketch: bytes = field(repr=False)
    # Faces left on the models' grid after clean-up: what an edit will see.
    grid_faces: int

    def sketch_image(self) -> NDArray[np.uint8]:
        """The sketch as an RGB uint8 array ``(H, W, 3)`` (needs Pillow)."""
        return decode_png(self.sketch)

    @classmethod
    def from_proto(cls, r: Any) -> ImportResult:
        """A result from its wire form (``ImportResponse``)."""
        return cls(mesh=Mesh.from_proto(r.mesh), sketch=r.sketch.png, grid_faces=r.grid_faces)
