"""Checks the add-on in a real Blender against a running orchestrator.

Run with a Python that has PyPI's ``bpy`` (or inside Blender: ``blender -b --python-exit-code 1
-P check_addon.py -- ARGS``); the Rust test tests/tests/blender.rs does:

    python check_addon.py --zip meshpad_blender.zip --sketch chair.png --out DIR

with ``MESHPAD_SERVER`` naming the orchestrator and ``BLENDER_USER_SCRIPTS`` a scratch folder
(the zip is installed there, as Edit > Preferences > Add-ons > Install does). It installs and
enables the zip, checks that gRPC comes from the zip, then: a bad sketch and a missing file
give a report with the reason, generate makes the active object, render_sketch writes its
sketch, the sketch is erased with Blender's image API, and edit changes the object in place.
Each result is compared with the same request made directly through the vendored client
(the server is deterministic for a seed): polygons, vertex positions bit for bit, and the
kept vertices unchanged. Prints one JSON line; exits 0 when every check holds, else 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path
from typing import Any

import bpy
import numpy as np

VIEW, SEED, CANDIDATES, MAX_FACES = "top-front-left", 3, 2, 200
ERASE_TOP = 50 / 128


class CheckFailed(Exception):
    pass


def check(cond: bool, what: str) -> None:
    if not cond:
        raise CheckFailed(what)


def co(obj: Any) -> np.ndarray:
    v = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", v)
    return v.reshape(-1, 3)


def as_mesh(client: Any, obj: Any) -> Any:
    """The object's mesh as the client's ``Mesh`` (mesh_io reads flat buffers)."""
    positions, indices = mesh_io().read(obj.data)
    return client.Mesh(np.reshape(positions, (-1, 3)), np.reshape(indices, (-1, 3)))


def mesh_io() -> Any:
    from meshpad_blender import mesh_io

    return mesh_io


def blender_co(vertices: np.ndarray) -> Any:
    """MeshPad positions (N, 3) in Blender's frame, as the add-on maps them."""
    return mesh_io().to_blender(np.asarray(vertices).ravel().tolist())


def check_source(obj: Any, result: Any) -> None:
    """The object records the result's source and library item, as the panel shows them."""
    check(obj["meshpad_source"] == (result.source or ""), f"source {obj['meshpad_source']!r}")
    item = result.library_item
    if item is None:
        check("meshpad_library_path" not in obj, "a library item recorded for none")
    else:
        check(obj["meshpad_library_path"] == item.path, "library path")
        check(obj["meshpad_library_licence"] == item.licence, "library licence")


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.ascontiguousarray(a, np.float32), np.ascontiguousarray(b, np.float32)
    return a.shape == b.shape and bool((a.view(np.uint32) == b.view(np.uint32)).all())


def ops_error(fn: Any, **kw: Any) -> str:
    """The message of the RuntimeError bpy.ops raises for an operator's error report."""
    try:
        fn(**kw)
    except RuntimeError as e:
        return str(e)
    raise CheckFailed(f"{fn} accepted {kw}")


def run(args: argparse.Namespace, summary: dict[str, Any]) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary["blender"] = bpy.app.version_string

    summary["step"] = "install"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_install(filepath=str(Path(args.zip).resolve()), overwrite=True)
    bpy.ops.preferences.addon_enable(module="meshpad_blender")
    import meshpad_blender
    from meshpad_blender import deps, preferences

    installed = Path(meshpad_blender.__file__).resolve().parent
    scripts = Path(os.environ["BLENDER_USER_SCRIPTS"]).resolve()
    check(scripts in installed.parents, f"add-on loaded from {installed}, not {scripts}")
    client = deps.client()
    import grpc

    check(
        Path(grpc.__file__).resolve().is_relative_to(installed / "_vendor"),
        f"grpc came from {grpc.__file__}, not the zip",
    )
    target = preferences.server(bpy.context)
    check(target == os.environ["MESHPAD_SERVER"], f"server {target}")
    mp = client.MeshPad(target, timeout=300)
    check(mp.health(), f"{target} is not SERVING")

    summary["step"] = "errors"
    not_png = out / "not-a-sketch.png"
    not_png.write_text("not a PNG")
    msg = ops_error(bpy.ops.meshpad.generate, filepath=str(not_png), view=VIEW)
    check("MeshPad server: INVALID_ARGUMENT" in msg and "Traceback" not in msg, msg)
    summary["bad_sketch_report"] = msg.strip()
    msg = ops_error(bpy.ops.meshpad.generate, filepath=str(out / "missing.png"))
    check("cannot read the sketch" in msg and "Traceback" not in msg, msg)
    msg = ops_error(bpy.ops.meshpad.edit, new=str(not_png))
    check("active object must be a mesh" in msg, msg)

    summary["step"] = "generate"
    sketch = Path(args.sketch).read_bytes()
    r = bpy.ops.meshpad.generate(
        filepath=args.sketch, view=VIEW, seed=SEED, candidates=CANDIDATES, max_faces=MAX_FACES
    )
    check(r == {"FINISHED"}, f"generate: {r}")
    obj = bpy.context.view_layer.objects.active
    check(obj is not None and obj.type == "MESH", f"active object {obj}")
    want = mp.generate(sketch, VIEW, seed=SEED, candidates=CANDIDATES, max_faces=MAX_FACES)
    check(
        len(obj.data.polygons) == want.mesh.num_faces,
        f"{len(obj.data.polygons)} polygons, the server made {want.mesh.num_faces}",
    )
    check(same_bits(co(obj), blender_co(want.mesh.vertices)), "generated positions")
    check(obj.select_get(), "the new object is not selected")
    check_source(obj, want)
    summary.update(generated_polygons=len(obj.data.polygons), generated_source=want.source)

    # The artist's changes that an edit must keep.
    obj.name = "Chair"
    obj.location = (1.0, 2.0, 0.5)
    obj.rotation_euler = (0.0, 0.0, 0.7)
    obj.scale = (2.0, 2.0, 2.0)
    material = bpy.data.materials.new("Wood")
    obj.data.materials.append(material)
    matrix = [list(row) for row in obj.matrix_basis]

    summary["step"] = "render_sketch"
    old_png = out / "old.png"
    r = bpy.ops.meshpad.render_sketch(filepath=str(old_png), view=VIEW)
    check(r == {"FINISHED"}, f"render_sketch: {r}")
    before = as_mesh(client, obj)
    check(before == want.mesh, "the object does not read back as the generated mesh")
    check(old_png.read_bytes() == mp.render_sketch(before, VIEW), "the sketch differs")
    check("MeshPad Chair" in bpy.data.images, "no image of the sketch")

    summary["step"] = "erase"
    img = bpy.data.images.load(str(old_png), check_existing=False)
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(h, w, 4)
    rows = round(h * ERASE_TOP)
    # Blender's rows run bottom-up: the top of the picture is the end of the buffer.
    erased_before = int((px[h - rows :, :, :3] < 0.5).any(axis=2).sum())
    check(erased_before > 0, "nothing to erase at the top of the sketch")
    px[h - rows :, :, :3] = 1.0
    img.pixels.foreach_set(px.ravel())
    new_png = out / "new.png"
    img.filepath_raw = str(new_png)
    img.file_format = "PNG"
    img.save()
    summary["erased_pixels"] = erased_before

    summary["step"] = "edit"
    old_co = co(obj)
    r = bpy.ops.meshpad.edit(
        old=str(old_png), new=str(new_png), view=VIEW, seed=SEED, max_faces=MAX_FACES
    )
    check(r == {"FINISHED"}, f"edit: {r}")
    check(bpy.context.view_layer.objects.active == obj, "the edited object is not active")
    e = mp.edit(
        before, new_png.read_bytes(), old_png.read_bytes(), VIEW, seed=SEED, max_faces=MAX_FACES
    )
    check(e.removed_faces.size > 0, "the erase removed no faces")
    check(
        len(obj.data.polygons) == e.mesh.num_faces,
        f"{len(obj.data.polygons)} polygons after the edit, the server made {e.mesh.num_faces}",
    )
    new_co = co(obj)
    check(same_bits(new_co, blender_co(e.mesh.vertices)), "edited positions")
    kept = np.nonzero(e.vertex_map >= 0)[0]
    check(same_bits(new_co[e.vertex_map[kept]], old_co[kept]), "a kept vertex moved")
    check(as_mesh(client, obj) == e.mesh, "the object is not the edited mesh")
    check_source(obj, e)
    check(obj.name == "Chair", f"renamed to {obj.name}")
    check([list(row) for row in obj.matrix_basis] == matrix, "the transform changed")
    check(list(obj.data.materials) == [material], f"materials {list(obj.data.materials)}")
    check(obj["meshpad_kept_faces"] == e.kept_faces, "kept faces not recorded")
    sk = bpy.data.images.get("MeshPad Chair")
    check(sk is not None and tuple(sk.size) == (w, h), "the regenerated sketch is not loaded")
    summary.update(
        removed_faces=int(e.removed_faces.size),
        kept_faces=int(e.kept_faces),
        edited_polygons=len(obj.data.polygons),
        kept_vertices=int(kept.size),
    )
    mp.close()
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "edited.blend"))


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser()
    parser.add_argument("--zip", required=True)
    parser.add_argument("--sketch", required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    summary: dict[str, Any] = {"step": "setup"}
    try:
        run(args, summary)
    except Exception as e:  # noqa: BLE001 - every failure is reported the same way
        traceback.print_exc()
        print(json.dumps({"ok": False, **summary, "error": f"{type(e).__name__}: {e}"}))
        return 1
    del summary["step"]
    print(json.dumps({"ok": True, **summary}))
    return 0


if __name__ == "__main__":
    code = main()
    if bpy.app.binary_path == "":
        # Blender as a Python module (PyPI's bpy) has no binary. bpy 4.2 crashes (SIGSEGV)
        # while the interpreter exits whenever a Python class was registered, even a bare
        # Operator subclass: exit at once with the result.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
