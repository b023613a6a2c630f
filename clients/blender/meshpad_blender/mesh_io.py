"""Blender meshes to and from MeshPad's arrays.

MeshPad's frame has +y up and +z at the object's front; Blender's has +z up and -y at the
front, so a MeshPad point (x, y, z) is Blender's (x, -z, y), as Blender's glTF importer
maps it. The map only swaps and negates float32 values, so a kept vertex keeps its position
bit for bit through a round trip.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def to_blender(vertices: np.ndarray) -> np.ndarray:
    """MeshPad positions (N, 3) as Blender coordinates."""
    v = np.asarray(vertices, dtype=np.float32)
    return np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)


def from_blender(co: np.ndarray) -> np.ndarray:
    """Blender coordinates (N, 3) as MeshPad positions."""
    c = np.asarray(co, dtype=np.float32)
    return np.stack([c[:, 0], c[:, 2], -c[:, 1]], axis=1)


def read(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of a Blender mesh in MeshPad's frame.

    A mesh of triangles is read face by face in its order (what MeshPad wrote comes back as
    it was); quads and n-gons are split into Blender's loop triangles.
    """
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    n = len(mesh.polygons)
    totals = np.empty(n, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    if n and (totals == 3).all():
        starts = np.empty(n, dtype=np.int32)
        mesh.polygons.foreach_get("loop_start", starts)
        loops = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", loops)
        faces = loops[starts[:, None] + np.arange(3)]
    else:
        mesh.calc_loop_triangles()
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
        faces = tris.reshape(-1, 3)
    return from_blender(co.reshape(-1, 3)), faces.astype(np.int64)


def write(mesh: Any, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Replaces a Blender mesh's geometry (its materials and other settings stay)."""
    mesh.clear_geometry()
    mesh.from_pydata(to_blender(vertices).tolist(), [], np.asarray(faces).tolist())
    # No validate(): it may drop or reorder faces, and the kept faces must stay as they are.
    mesh.update()
