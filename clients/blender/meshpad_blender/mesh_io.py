"""Blender meshes to and from MeshPad's flat buffers, without numpy.

MeshPad's frame has +y up and +z at the object's front; Blender's has +z up and -y at the
front, so a MeshPad point (x, y, z) is Blender's (x, -z, y), as Blender's glTF importer
maps it. The map only swaps and negates float32 values, so a kept vertex keeps its position
bit for bit through a round trip.

Blender's ``foreach_get`` fills ``array.array`` buffers as it fills numpy arrays (the buffer
protocol: ``'f'`` for float properties, ``'i'`` for int ones), so nothing here needs numpy,
which a Blender's Python may lack (Debian's package has none).
"""

from __future__ import annotations

from array import array
from typing import Any, Sequence


def to_blender(positions: Sequence[float]) -> list[tuple[float, float, float]]:
    """MeshPad positions (x, y, z per vertex, flat) as Blender coordinates, one per vertex."""
    p = list(positions)
    return list(zip(p[0::3], [-z for z in p[2::3]], p[1::3]))


def from_blender(co: Sequence[float]) -> array:
    """Blender coordinates (x, y, z per vertex, flat) as MeshPad positions, flat float32."""
    out = array("f", co)
    out[1::3], out[2::3] = array("f", co[2::3]), array("f", [-y for y in co[1::3]])
    return out


def _buffer(code: str, n: int) -> array:
    return array(code, bytes(array(code).itemsize * n))


def read(mesh: Any) -> tuple[array, array]:
    """``(positions, indices)`` of a Blender mesh in MeshPad's frame: x, y, z per vertex and
    three vertex indices per face, flat.

    A mesh of triangles is read face by face in its order (what MeshPad wrote comes back as
    it was); quads and n-gons are split into Blender's loop triangles.
    """
    co = _buffer("f", len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    n = len(mesh.polygons)
    totals = _buffer("i", n)
    mesh.polygons.foreach_get("loop_total", totals)
    if n and all(t == 3 for t in totals):
        starts = _buffer("i", n)
        mesh.polygons.foreach_get("loop_start", starts)
        loops = _buffer("i", len(mesh.loops))
        mesh.loops.foreach_get("vertex_index", loops)
        faces = array("i", [loops[s + k] for s in starts for k in range(3)])
    else:
        mesh.calc_loop_triangles()
        faces = _buffer("i", len(mesh.loop_triangles) * 3)
        mesh.loop_triangles.foreach_get("vertices", faces)
    return from_blender(co), faces


def write(mesh: Any, positions: Sequence[float], indices: Sequence[int]) -> None:
    """Replaces a Blender mesh's geometry (its materials and other settings stay)."""
    idx = list(indices)
    faces = list(zip(idx[0::3], idx[1::3], idx[2::3]))
    mesh.clear_geometry()
    mesh.from_pydata(to_blender(positions), [], faces)
    # No validate(): it may drop or reorder faces, and the kept faces must stay as they are.
    mesh.update()
