"""The sidebar panel (3D view, N, tab "MeshPad") and the settings it keeps in the scene.

The panel's loop: Generate from a sketch; Render sketch writes the active object's sketch
(the old one) and a copy to paint on (the new one), shown as Blender images; erase or draw
on the new one in the Image Editor and save it (Image > Save); Edit sends both. "Sources"
picks where new geometry may come from (the model, the server's library, or both); after a
Generate or Edit the panel says which it came from, with the library item's path and licence.

No ``from __future__ import annotations`` here: Blender reads the property annotations as
objects.
"""

import os
import shutil

import bpy

from . import operators, preferences, sketches


class MeshPadSettings(bpy.types.PropertyGroup):
    sketch: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Sketch", subtype="FILE_PATH", description="PNG to generate from"
    )
    view: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="View", items=operators.VIEWS, default=operators.DEFAULT_VIEW
    )
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)  # type: ignore[valid-type]
    max_faces: bpy.props.IntProperty(  # type: ignore[valid-type]
        name="Max faces", default=operators.DEFAULT_MAX_FACES, min=0, max=4096
    )
    sources: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="Sources",
        items=operators.SOURCES,
        default=operators.DEFAULT_SOURCES,
        description="Where the new geometry may come from: the model, the library, or both",
    )
    old: bpy.props.StringProperty(name="Old", subtype="FILE_PATH")  # type: ignore[valid-type]
    new: bpy.props.StringProperty(name="New", subtype="FILE_PATH")  # type: ignore[valid-type]


class MESHPAD_OT_prepare_edit(bpy.types.Operator):
    """Render the active object's sketch as the old sketch and copy it as the new one to paint on"""

    bl_idname = "meshpad.prepare_edit"
    bl_label = "Render sketch to paint on"
    bl_options = {"REGISTER"}

    def execute(self, context: bpy.types.Context) -> set:
        s = context.scene.meshpad
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            self.report({"ERROR"}, "MeshPad: the active object must be a mesh")
            return {"CANCELLED"}
        folder = bpy.app.tempdir or os.path.abspath(".")
        old = os.path.join(folder, f"meshpad-{obj.name}-old.png")
        r = bpy.ops.meshpad.render_sketch(filepath=old, view=s.view)
        if "FINISHED" not in r:
            return {"CANCELLED"}
        new = os.path.join(folder, f"meshpad-{obj.name}-new.png")
        shutil.copyfile(old, new)
        s.old, s.new = old, new
        img = sketches.show(new, f"MeshPad {obj.name} (paint, then save)")
        # Painted pixels must reach the file Edit reads: keep it unpacked.
        if img.packed_file is not None:
            img.unpack(method="REMOVE")
        return {"FINISHED"}


class MESHPAD_PT_panel(bpy.types.Panel):
    bl_label = "MeshPad"
    bl_idname = "MESHPAD_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "MeshPad"

    def draw(self, context: bpy.types.Context) -> None:
        s = context.scene.meshpad
        layout = self.layout
        layout.label(text=f"Server: {preferences.server(context)}")
        layout.prop(s, "view")
        col = layout.column(align=True)
        col.prop(s, "seed")
        col.prop(s, "max_faces")
        layout.prop(s, "sources", text="From")

        box = layout.box()
        box.label(text="Generate", icon="MESH_MONKEY")
        box.prop(s, "sketch", text="")
        op = box.operator(operators.MESHPAD_OT_generate.bl_idname, text="Generate")
        op.filepath, op.view, op.seed, op.max_faces = s.sketch, s.view, s.seed, s.max_faces
        op.sources = s.sources

        box = layout.box()
        obj = context.active_object
        box.label(text=f"Edit {obj.name}" if obj is not None else "Edit", icon="GREASEPENCIL")
        box.operator(MESHPAD_OT_prepare_edit.bl_idname, icon="IMAGE_DATA")
        box.prop(s, "old")
        box.prop(s, "new")
        op = box.operator(operators.MESHPAD_OT_edit.bl_idname, text="Edit")
        op.old, op.new, op.view = s.old, s.new, s.view
        op.seed, op.max_faces, op.sources = s.seed, s.max_faces, s.sources
        if obj is not None and "meshpad_kept_faces" in obj:
            box.label(text=f"Last edit kept {obj['meshpad_kept_faces']} faces")
        if obj is not None and "meshpad_source" in obj:
            draw_source(layout.box(), obj)


def draw_source(box: "bpy.types.UILayout", obj: "bpy.types.Object") -> None:
    """What the object's last Generate or Edit made its new geometry from."""
    source = str(obj.get("meshpad_source", ""))
    box.label(
        text=f"Source: {operators.SOURCE_LABELS.get(source, source)}", icon="INFO"
    )
    if "meshpad_library_path" in obj:
        box.label(text=f"Item: {obj['meshpad_library_path']}")
        licence = str(obj.get("meshpad_library_licence", ""))
        box.label(text=f"Licence: {licence}" if licence else "Licence: none given")


CLASSES = (MeshPadSettings, MESHPAD_OT_prepare_edit, MESHPAD_PT_panel)


def register() -> None:
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.meshpad = bpy.props.PointerProperty(type=MeshPadSettings)


def unregister() -> None:
    del bpy.types.Scene.meshpad
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
