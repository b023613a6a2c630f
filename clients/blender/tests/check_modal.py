"""Checks the operators' UI path (invoke: a worker thread and a modal operator) in Blender's
UI, against a running orchestrator.

    xvfb-run -a blender --factory-startup -P check_modal.py -- --zip ZIP --sketch chair.png

with ``MESHPAD_SERVER`` naming the orchestrator and ``BLENDER_USER_SCRIPTS`` a scratch
folder; tests/tests/blender.rs runs it where Debian's ``blender`` and ``xvfb-run`` are.
``meshpad.generate`` invoked from the 3D view must return RUNNING_MODAL before the result is
in (the call is on a worker thread; Blender's event loop goes on), then the modal operator
puts in the object the server makes for that request, active. Prints one JSON line and
quits with 0, or exits 1.
"""

import argparse
import json
import os
import sys
import time
import traceback

import bpy

argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
parser = argparse.ArgumentParser()
parser.add_argument("--zip", required=True)
parser.add_argument("--sketch", required=True)
args = parser.parse_args(argv)

# Two candidates, as check_addon.py asks: the server's recipe of 8 takes minutes on a busy
# 2-core machine, past the add-on's deadline, and the UI path is the same for any number.
SEED, CANDIDATES, MAX_FACES = 5, 2, 200
# The add-on's call deadline is 300 s (its preferences' default); past it, the call has failed
# with a report in the UI and the object will never come.
LIMIT_S = 330
state = {"ticks": 0, "start": time.monotonic()}


def fail(e):
    traceback.print_exc()
    print(json.dumps({"ok": False, "error": f"{type(e).__name__}: {e}"}), flush=True)
    os._exit(1)


def start():
    try:
        bpy.ops.preferences.addon_install(filepath=args.zip, overwrite=True)
        bpy.ops.preferences.addon_enable(module="meshpad_blender")
        for o in list(bpy.data.objects):
            bpy.data.objects.remove(o)
        win = bpy.context.window_manager.windows[0]
        area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
        region = next(r for r in area.regions if r.type == "WINDOW")
        with bpy.context.temp_override(window=win, area=area, region=region):
            r = bpy.ops.meshpad.generate(
                "INVOKE_DEFAULT",
                filepath=args.sketch,
                seed=SEED,
                candidates=CANDIDATES,
                max_faces=MAX_FACES,
            )
        assert r == {"RUNNING_MODAL"}, f"invoke returned {r}"
        # Returned while the call is still out: nothing is in the scene yet.
        assert len(bpy.data.objects) == 0, "the object was there before invoke returned"
        bpy.app.timers.register(wait, first_interval=0.1)
    except Exception as e:  # noqa: BLE001
        fail(e)
    return None


def wait():
    try:
        state["ticks"] += 1
        obj = bpy.data.objects.get("MeshPad")
        if obj is None:
            waited = time.monotonic() - state["start"]
            if waited > LIMIT_S:
                raise TimeoutError(
                    f"no object after {waited:.0f} s: the call failed (its report is in the UI)"
                )
            return 0.1
        from meshpad_blender import deps, mesh_io

        client = deps.client()
        with client.MeshPad(os.environ["MESHPAD_SERVER"]) as mp:
            want = mp.generate(
                open(args.sketch, "rb").read(),
                seed=SEED,
                candidates=CANDIDATES,
                max_faces=MAX_FACES,
            ).mesh
        import numpy as np

        v, f = mesh_io.read(obj.data)
        got = client.Mesh(np.reshape(v, (-1, 3)), np.reshape(f, (-1, 3)))
        assert got == want, "the object is not the server's mesh"
        assert bpy.context.view_layer.objects.active == obj, "the object is not active"
        print(json.dumps({
            "ok": True,
            "blender": bpy.app.version_string,
            "polygons": len(obj.data.polygons),
            "event_loop_ticks_while_waiting": state["ticks"],
        }), flush=True)
        bpy.ops.wm.quit_blender()
    except Exception as e:  # noqa: BLE001
        fail(e)
    return None


bpy.app.timers.register(start, first_interval=1.0)
