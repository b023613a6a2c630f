"""Checks the add-on in a Blender whose Python has no numpy (as Debian's package has none),
against a stand-in orchestrator: no MeshPad server needed.

    python check_no_numpy.py --zip meshpad_blender.zip --out DIR          # PyPI's bpy
    blender -b --factory-startup --python-exit-code 1 -P check_no_numpy.py -- --zip ... --out ...

with ``BLENDER_USER_SCRIPTS`` a scratch folder (tests/tests/blender.rs runs it). numpy is made
unimportable first (``sys.modules["numpy"] = None``), then: the zip installs and enables,
every module of the add-on imports, and a gRPC server in this process (the zip's grpcio)
stands in for the orchestrator, answering fixed results. Through the operators: generate
sends the chosen sources and puts in the answer's mesh bit for bit, with its source and
library item recorded and shown in the panel; render_sketch writes the answer's PNG; edit
sends the object's mesh bit for bit and replaces it in place; a server error, an empty and a
missing sketch file are reports with their reasons. Prints one JSON line; exits 0 when every
check holds, else 1.
"""

from __future__ import annotations

import sys

# Before anything else: `import numpy` now raises ImportError, as where it is not installed.
sys.modules["numpy"] = None  # type: ignore[assignment]

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import pkgutil  # noqa: E402
import struct  # noqa: E402
import traceback  # noqa: E402
import zlib  # noqa: E402
from array import array  # noqa: E402
from concurrent import futures  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import bpy  # noqa: E402

VIEW = "top-front"
# float32 values that a careless conversion would change: a negative zero, a subnormal, the
# largest finite float32, one with all mantissa bits set, and 0.1.
AWKWARD = [
    struct.unpack("<f", struct.pack("<I", bits))[0]
    for bits in (0x80000000, 0x00000001, 0x7F7FFFFF, 0x3FFFFFFF, 0x3DCCCCCD)
]
# MeshPad frame: x, y, z per vertex; two triangles.
POSITIONS = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] + AWKWARD + [-0.5]
INDICES = [0, 1, 2, 2, 3, 4]


def png(width: int, height: int) -> bytes:
    """A white 8-bit grey PNG, made without numpy or Pillow."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    rows = b"".join(b"\x00" + b"\xff" * width for _ in range(height))
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b"")
    )


PNG = png(4, 4)


class CheckFailed(Exception):
    pass


def check(cond: bool, what: str) -> None:
    if not cond:
        raise CheckFailed(what)


def ops_error(fn: Any, **kw: Any) -> str:
    try:
        fn(**kw)
    except RuntimeError as e:
        return str(e)
    raise CheckFailed(f"{fn} accepted {kw}")


class Labels:
    """A stand-in for a panel's layout: records the labels drawn."""

    def __init__(self) -> None:
        self.texts: list[str] = []

    def label(self, text: str = "", **_: Any) -> None:
        self.texts.append(text)

    def box(self) -> "Labels":
        return self


class StandIn:
    """The orchestrator's Generate, Edit and RenderSketch, answering fixed results."""

    def __init__(self, mc: Any) -> None:
        self.mc = mc
        self.requests: list[tuple[str, Any]] = []

    def result(self, source: int, item: Any = None, kept: int = 0) -> Any:
        t = self.mc.types_pb2
        r = t.EditResult(
            mesh=t.Mesh(positions=POSITIONS, indices=INDICES),
            sketch=t.Sketch(png=PNG),
            kept_faces=kept,
            source=source,
        )
        if item is not None:
            r.library_item.CopyFrom(item)
        return r

    def generate(self, request: Any, context: Any) -> Any:
        self.requests.append(("Generate", request))
        if request.sketch.png == b"refuse me":
            import grpc

            context.abort(grpc.StatusCode.INVALID_ARGUMENT, "invalid sketch.png: stand-in refusal")
        item = self.mc.types_pb2.LibraryItem(
            path="chairs/ladder-back.glb", sha256="ab" * 32, licence="CC-BY-4.0", index=3
        )
        return self.result(self.mc.types_pb2.SOURCE_LIBRARY, item)

    def edit(self, request: Any, context: Any) -> Any:
        self.requests.append(("Edit", request))
        return self.result(self.mc.types_pb2.SOURCE_MODEL, kept=1)

    def render_sketch(self, request: Any, context: Any) -> Any:
        self.requests.append(("RenderSketch", request))
        return self.mc.types_pb2.Sketch(png=PNG)

    def serve(self) -> tuple[Any, int]:
        import grpc

        pb, t = self.mc.pb, self.mc.types_pb2
        handler = grpc.method_handlers_generic_handler(
            "meshpad.v1.Orchestrator",
            {
                "Generate": grpc.unary_unary_rpc_method_handler(
                    self.generate, pb.GenerateRequest.FromString, t.EditResult.SerializeToString
                ),
                "Edit": grpc.unary_unary_rpc_method_handler(
                    self.edit, pb.EditRequest.FromString, t.EditResult.SerializeToString
                ),
                "RenderSketch": grpc.unary_unary_rpc_method_handler(
                    self.render_sketch,
                    pb.RenderSketchRequest.FromString,
                    t.Sketch.SerializeToString,
                ),
            },
        )
        server = grpc.server(futures.ThreadPoolExecutor(max_workers=2))
        server.add_generic_rpc_handlers((handler,))
        port = server.add_insecure_port("127.0.0.1:0")
        server.start()
        return server, port


def co(obj: Any) -> array:
    v = array("f", bytes(4 * 3 * len(obj.data.vertices)))
    obj.data.vertices.foreach_get("co", v)
    return v


def run(args: argparse.Namespace, summary: dict[str, Any]) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary["blender"] = bpy.app.version_string

    summary["step"] = "install"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_install(filepath=str(Path(args.zip).resolve()), overwrite=True)
    bpy.ops.preferences.addon_enable(module="meshpad_blender")
    import meshpad_blender
    from meshpad_blender import deps, mesh_io, operators, ui

    check(hasattr(bpy.types, "MESHPAD_PT_panel"), "the panel is not registered")
    modules = [
        m.name
        for m in pkgutil.iter_modules(meshpad_blender.__path__)
        if not m.name.startswith("_")
    ]
    for name in modules:
        importlib.import_module(f"meshpad_blender.{name}")
    mc = deps.client()
    check(sys.modules.get("numpy") is None, "numpy was imported")
    summary["modules"] = sorted(modules)

    summary["step"] = "stand-in server"
    stand_in = StandIn(mc)
    server, port = stand_in.serve()
    os.environ["MESHPAD_SERVER"] = f"127.0.0.1:{port}"

    summary["step"] = "errors"
    refused = out / "refused.png"
    refused.write_bytes(b"refuse me")
    msg = ops_error(bpy.ops.meshpad.generate, filepath=str(refused), view=VIEW)
    check("MeshPad server: INVALID_ARGUMENT: invalid sketch.png" in msg, msg)
    check("Traceback" not in msg, msg)
    empty = out / "empty.png"
    empty.write_bytes(b"")
    msg = ops_error(bpy.ops.meshpad.generate, filepath=str(empty), view=VIEW)
    check("is empty (0 bytes)" in msg and "Traceback" not in msg, msg)
    summary["empty_sketch_report"] = msg.strip()
    msg = ops_error(bpy.ops.meshpad.generate, filepath=str(out / "missing.png"))
    check("cannot read the sketch" in msg and "Traceback" not in msg, msg)

    summary["step"] = "generate"
    sketch = out / "sketch.png"
    sketch.write_bytes(PNG)
    stand_in.requests.clear()
    r = bpy.ops.meshpad.generate(
        filepath=str(sketch), view=VIEW, seed=7, max_faces=50, sources="library"
    )
    check(r == {"FINISHED"}, f"generate: {r}")
    (method, req), = stand_in.requests
    check(method == "Generate", method)
    check(req.sketch.png == PNG, "the sketch sent is not the file's bytes")
    check(req.sampling.sources == mc.types_pb2.CANDIDATE_SOURCES_LIBRARY, f"{req.sampling}")
    check((req.sampling.seed, req.sampling.max_faces) == (7, 50), f"{req.sampling}")
    check(not req.sampling.HasField("candidates"), "candidates 0 should be the server's")
    obj = bpy.context.view_layer.objects.active
    check(obj is not None and obj.type == "MESH", f"active object {obj}")
    want_co = array("f", [c for v in mesh_io.to_blender(POSITIONS) for c in v])
    check(co(obj).tobytes() == want_co.tobytes(), "generated positions are not bit for bit")
    positions, indices = mesh_io.read(obj.data)
    check(positions.tobytes() == array("f", POSITIONS).tobytes(), "positions do not read back")
    check(list(indices) == INDICES, f"faces read back as {list(indices)}")
    check(obj["meshpad_source"] == "library", f"source {obj.get('meshpad_source')!r}")
    check(obj["meshpad_library_path"] == "chairs/ladder-back.glb", "library path")
    check(obj["meshpad_library_licence"] == "CC-BY-4.0", "library licence")
    check(obj["meshpad_library_sha256"] == "ab" * 32, "library sha256")
    check(obj["meshpad_library_index"] == 3, "library index")
    panel = Labels()
    ui.draw_source(panel, obj)
    check(
        panel.texts
        == [
            "Source: a library item",
            "Item: chairs/ladder-back.glb",
            "Licence: CC-BY-4.0",
        ],
        f"the panel shows {panel.texts}",
    )
    summary["panel_after_generate"] = panel.texts

    summary["step"] = "render_sketch"
    old_png = out / "old.png"
    r = bpy.ops.meshpad.render_sketch(filepath=str(old_png), view=VIEW)
    check(r == {"FINISHED"}, f"render_sketch: {r}")
    check(old_png.read_bytes() == PNG, "the sketch written is not the server's")
    req = stand_in.requests[-1][1]
    check(list(req.mesh.positions) == list(array("f", POSITIONS)), "the mesh sent moved")

    summary["step"] = "edit"
    name = obj.name
    stand_in.requests.clear()
    r = bpy.ops.meshpad.edit(new=str(sketch), view=VIEW, seed=2, sources="model")
    check(r == {"FINISHED"}, f"edit: {r}")
    (method, req), = stand_in.requests
    check(method == "Edit" and req.old_sketch == b"", "no old sketch means the mesh's own")
    check(req.sampling.sources == mc.types_pb2.CANDIDATE_SOURCES_MODEL, f"{req.sampling}")
    sent = array("f", req.mesh.positions)
    check(sent.tobytes() == array("f", POSITIONS).tobytes(), "the mesh sent is not bit for bit")
    check(list(req.mesh.indices) == INDICES, "the faces sent")
    check(bpy.data.objects.get(name) is obj, "the object was replaced")
    check(obj["meshpad_source"] == "model" and obj["meshpad_kept_faces"] == 1, "edit recorded")
    check("meshpad_library_path" not in obj, "the last library item is still recorded")
    panel = Labels()
    ui.draw_source(panel, obj)
    check(panel.texts == ["Source: the model"], f"the panel shows {panel.texts}")
    check(operators.SOURCE_LABELS[""] == "nothing generated", "label of no source")

    check(sys.modules.get("numpy") is None, "numpy was imported")
    server.stop(None)


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser()
    parser.add_argument("--zip", required=True)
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
    sys.stdout.flush()
    sys.stderr.flush()
    if bpy.app.binary_path == "":
        # PyPI's bpy 4.2 crashes while the interpreter exits once a class was registered
        # (see check_addon.py): exit at once with the result.
        os._exit(code)
    sys.exit(code)
