"""Makes the README's screenshot of the add-on in Blender's UI (docs/blender-addon.png).

    xvfb-run -s "-screen 0 1600x900x24" blender --factory-startup --enable-event-simulate \\
        -P clients/blender/screenshot.py -- --zip ZIP --sketch examples/sketches/chair.png \\
        --out docs/blender-addon.png

with ``MESHPAD_SERVER`` naming a running orchestrator. It installs the zip, generates the
chair, renders its sketch to paint on (the panel's "Render sketch to paint on"), opens the
sidebar's MeshPad tab (a simulated click on it: Blender 3.4 has no Python API for the
sidebar's tab) and the sketch in an Image Editor, takes Blender's own screenshot
and quits.
"""

import argparse
import math
import sys

import bpy
from mathutils import Euler

argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
parser = argparse.ArgumentParser()
parser.add_argument("--zip", required=True)
parser.add_argument("--sketch", required=True)
parser.add_argument("--out", required=True)
args = parser.parse_args(argv)


def areas(kind):
    return [a for a in bpy.context.window_manager.windows[0].screen.areas if a.type == kind]


def setup():
    bpy.ops.preferences.addon_install(filepath=args.zip, overwrite=True)
    bpy.ops.preferences.addon_enable(module="meshpad_blender")
    for o in list(bpy.data.objects):
        if o.type == "MESH":
            bpy.data.objects.remove(o)
    s = bpy.context.scene.meshpad
    s.sketch = args.sketch
    bpy.ops.meshpad.generate(filepath=args.sketch, view=s.view)
    bpy.ops.meshpad.prepare_edit()
    win = bpy.context.window_manager.windows[0]
    view3d = areas("VIEW_3D")[0]
    view3d.spaces[0].show_region_ui = True
    view3d.spaces[0].shading.type = "SOLID"
    region = next(r for r in view3d.regions if r.type == "WINDOW")
    # Seen from the sketch's view (top-front-left: azimuth -45, elevation 30).
    r3d = view3d.spaces[0].region_3d
    r3d.view_perspective = "PERSP"
    r3d.view_rotation = Euler((math.radians(60), 0.0, math.radians(-45))).to_quaternion()
    with bpy.context.temp_override(window=win, area=view3d, region=region):
        bpy.ops.view3d.view_selected()
    props = areas("PROPERTIES")[0]
    props.type = "IMAGE_EDITOR"
    img = bpy.data.images[f"MeshPad {bpy.context.active_object.name} (paint, then save)"]
    props.spaces[0].image = img
    return None


def fit():
    win = bpy.context.window_manager.windows[0]
    area = areas("IMAGE_EDITOR")[0]
    region = next(r for r in area.regions if r.type == "WINDOW")
    with bpy.context.temp_override(window=win, area=area, region=region):
        bpy.ops.image.view_all(fit_view=True)
    return None


def splash():
    win = bpy.context.window_manager.windows[0]
    win.event_simulate(type="ESC", value="PRESS")
    win.event_simulate(type="ESC", value="RELEASE")
    return None


def tabs():
    win = bpy.context.window_manager.windows[0]
    view3d = areas("VIEW_3D")[0]
    ui = next(r for r in view3d.regions if r.type == "UI")
    # The sidebar's tabs run down its right edge: Item, Tool, View, then MeshPad, whose middle
    # is this far below the top at a UI scale of 1 (Blender 3.4 to 4.x).
    scale = bpy.context.preferences.system.ui_scale
    x = ui.x + ui.width - round(12 * scale)
    y = ui.y + ui.height - round(167 * scale)
    win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    win.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    win.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
    # Away from the buttons, so none is drawn highlighted.
    win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=ui.x // 2, y=ui.y + 40)
    return None


def shot():
    win = bpy.context.window_manager.windows[0]
    area = areas("VIEW_3D")[0]
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screenshot(filepath=args.out)
    bpy.ops.wm.quit_blender()
    return None


# The UI takes a moment to come up under Xvfb; the splash and the tab click are sent twice in
# case the first went before the window took events (a second does nothing).
bpy.app.timers.register(setup, first_interval=1.0)
bpy.app.timers.register(splash, first_interval=2.0)
bpy.app.timers.register(fit, first_interval=3.0)
bpy.app.timers.register(splash, first_interval=3.5)
bpy.app.timers.register(tabs, first_interval=4.5)
bpy.app.timers.register(tabs, first_interval=6.0)
bpy.app.timers.register(shot, first_interval=8.5)
