"""Sketch files and the Blender images that show them."""

from __future__ import annotations

import os
from typing import Any

import bpy


def path(p: str) -> str:
    """An absolute file path (Blender's ``//`` means the .blend file's folder)."""
    return os.path.abspath(bpy.path.abspath(p)) if p else ""


def read(p: str, what: str) -> bytes:
    """The bytes of a sketch file; a missing or empty one is a clear error, not a traceback."""
    full = path(p)
    if not full:
        raise ValueError(f"no {what} file given")
    try:
        with open(full, "rb") as f:
            data = f.read()
    except OSError as e:
        raise ValueError(f"cannot read the {what} {full}: {e.strerror}") from None
    if not data:
        raise ValueError(f"the {what} {full} is empty (0 bytes): save the image first")
    return data


def out_path(p: str, obj_name: str) -> str:
    """Where a regenerated sketch goes: ``p``, else Blender's session temp folder."""
    if p:
        return path(p)
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in obj_name)
    return os.path.join(bpy.app.tempdir or os.path.abspath("."), f"meshpad-{safe}-sketch.png")


def write(p: str, png: bytes) -> None:
    """Writes a PNG, making its folder."""
    folder = os.path.dirname(p)
    if folder:
        os.makedirs(folder, exist_ok=True)
    with open(p, "wb") as f:
        f.write(png)


def show(p: str, name: str) -> Any:
    """The Blender image ``name`` showing the file ``p`` (reloaded when it exists)."""
    img = bpy.data.images.get(name)
    if img is None:
        img = bpy.data.images.load(p, check_existing=False)
        img.name = name
    else:
        if img.packed_file is not None:
            img.unpack(method="REMOVE")
        img.filepath = p
        img.reload()
    # A file in the session's temp folder goes with Blender; packed, it stays in the .blend.
    if bpy.app.tempdir and os.path.abspath(p).startswith(os.path.abspath(bpy.app.tempdir)):
        img.pack()
    return img
