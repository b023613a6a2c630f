"""The add-on's preferences: which orchestrator to talk to.

No ``from __future__ import annotations`` here: Blender reads the property annotations as
objects.
"""

import os
from typing import Optional

import bpy

DEFAULT_SERVER = "127.0.0.1:50050"


class MeshPadPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    server: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Server",
        description=(
            "Orchestrator address (host:port, http:// or https://); empty: MESHPAD_SERVER, "
            f"else {DEFAULT_SERVER}"
        ),
        default="",
    )
    timeout: bpy.props.FloatProperty(  # type: ignore[valid-type]
        name="Timeout (s)",
        description="Deadline of each call; generation on a CPU takes a while",
        default=300.0,
        min=1.0,
    )

    def draw(self, context: bpy.types.Context) -> None:
        col = self.layout.column()
        col.prop(self, "server")
        col.label(text=f"In use: {server(context)}")
        col.prop(self, "timeout")


def _prefs(context: bpy.types.Context) -> Optional[MeshPadPreferences]:
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon is not None else None


def server(context: bpy.types.Context) -> str:
    """The orchestrator: the preference, else ``MESHPAD_SERVER``, else 127.0.0.1:50050."""
    p = _prefs(context)
    if p is not None and p.server.strip():
        return p.server.strip()
    return os.environ.get("MESHPAD_SERVER", "").strip() or DEFAULT_SERVER


def timeout(context: bpy.types.Context) -> float:
    """The deadline of each call, in seconds."""
    p = _prefs(context)
    return float(p.timeout) if p is not None else 300.0


def register() -> None:
    bpy.utils.register_class(MeshPadPreferences)


def unregister() -> None:
    bpy.utils.unregister_class(MeshPadPreferences)
