"""Sketches as PNG bytes or uint8 image arrays.

The server reads and writes PNG; arrays are encoded and decoded with Pillow, imported only
when an array is converted (so code that passes PNG bytes, like the Blender add-on, does
without it).
"""

from __future__ import annotations

import io
import os
from typing import Union

import numpy as np
from numpy.typing import NDArray

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

SketchLike = Union[bytes, "os.PathLike[str]", str, NDArray[np.uint8]]
"""PNG (or, for photos, JPEG) bytes, a path to such a file, or a uint8 image array:
``(H, W)`` grey, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA."""

def encode_png(image: NDArray[np.uint8]) -> bytes:
    """A uint8 image array as PNG bytes."""
    from PIL import Image

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise ValueError(f"a sketch array must be uint8, not {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (3, 4))):
        raise ValueError(f"a sketch array is (H, W), (H, W, 3) or (H, W, 4), not {arr.shape}")
    out = io.BytesIO()
    # Pillow reads L, RGB or RGBA from the uint8 array's shape.
    Image.fromarray(np.ascontiguousarray(arr)).save(out, format="PNG")
    return out.getvalue()


def decode_png(data: bytes) -> NDArray[np.uint8]:
    """PNG bytes as an RGB uint8 array ``(H, W, 3)``, the form the server draws sketches in."""
    from PIL import Image

    with Image.open(io.BytesIO(data)) as img:
        return np.asarray(img.convert("RGB"), dtype=np.uint8)


def sketch_bytes(sketch: SketchLike) -> bytes:
    """The bytes to send for a sketch given in any of its accepted forms."""
    if isinstance(sketch, (bytes, bytearray, memoryview)):
        return bytes(sketch)
    if isinstance(sketch, (str, os.PathLike)):
        with open(sketch, "rb") as f:
            return f.read()
    if isinstance(sketch, np.ndarray):
        return encode_png(sketch)
    raise TypeError(
        f"a sketch is PNG bytes, a path or a uint8 array, not {type(sketch).__name__}"
    )
