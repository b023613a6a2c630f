"""Views: the five named evaluation views or any (azimuth, elevation) in degrees."""

from __future__ import annotations

from typing import Union

from ._proto import types_pb2

# Azimuth of each named view; all are at ELEVATION_DEG (the server's `sketch` crate).
NAMED_VIEWS: dict[str, float] = {
    "top-left": -90.0,
    "top-front-left": -45.0,
    "top-front": 0.0,
    "top-front-right": 45.0,
    "top-right": 90.0,
}
ELEVATION_DEG = 30.0
DEFAULT_VIEW = "top-front-left"

ViewLike = Union[str, "tuple[float, float]"]
"""A view name (``"top-front-left"``) or ``(azimuth_deg, elevation_deg)``."""


def resolve(view: ViewLike) -> tuple[float, float]:
    """``(azimuth_deg, elevation_deg)`` of a view name or pair.

    Raises ValueError for an unknown name; the range of a pair is the server's to check
    (it answers INVALID_ARGUMENT naming the field).
    """
    if isinstance(view, str):
        key = view.strip().lower()
        if key not in NAMED_VIEWS:
            names = ", ".join(NAMED_VIEWS)
            raise ValueError(f"unknown view {view!r} (expected one of {names})")
        return NAMED_VIEWS[key], ELEVATION_DEG
    azimuth, elevation = view
    return float(azimuth), float(elevation)


def to_proto(view: ViewLike) -> types_pb2.View:
    """The wire form of a view."""
    azimuth, elevation = resolve(view)
    return types_pb2.View(azimuth_deg=azimuth, elevation_deg=elevation)
