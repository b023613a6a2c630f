#!/usr/bin/env python3
"""Writes every item of a library file as an OBJ file (full-precision vertices) into a folder:
a folder of a few thousand meshes to time `meshpad library build` on.
Usage: library_folder.py LIBRARY.safetensors OUT_DIR"""
import os
import sys

from safetensors.numpy import load_file

lib, out = sys.argv[1], sys.argv[2]
t = load_file(lib)
pos, faces = t["full_positions"], t["full_faces"]
vo, fo = t["full_vertex_offsets"], t["full_face_offsets"]
os.makedirs(out, exist_ok=True)
for i in range(len(vo) - 1):
    v = pos[vo[i]:vo[i + 1]]
    f = faces[fo[i]:fo[i + 1]]
    with open(os.path.join(out, f"item-{i:05}.obj"), "w") as fh:
        fh.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
