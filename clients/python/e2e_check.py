#!/usr/bin/env python3
"""End-to-end check of a running orchestrator through the Python client.

Run by the Rust end-to-end test:

    python3 clients/python/e2e_check.py --target 127.0.0.1:PORT \
        --sketch examples/sketches/chair.png --import-file PATH

Prints one JSON line on stdout: ``{"ok": true, ...}`` and exits 0, or
``{"ok": false, "step": ..., "error": ...}`` and exits 1. Exits 3 (after a JSON line with
``"skipped": true``) when the client's Python dependencies are not installed, so a caller
can skip rather than fail. The generated modules are (re)made first when missing or older
than the protos.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

HERE = Path(__file__).resolve().parent
PROTO_DIR = HERE.parent.parent / "proto"
GEN_MARKER = HERE / "meshpad_client" / "_gen" / "meshpad" / "v1" / "orchestrator_pb2_grpc.py"

AZIMUTH, ELEVATION, SEED, CANDIDATES = -45.0, 30.0, 3, 2
BAD_AZIMUTH = 500.0
EXIT_FAILED, EXIT_SKIPPED = 1, 3


class CheckFailed(Exception):
    """A check that did not hold; the message says what was expected."""


def emit(record: dict[str, Any]) -> None:
    print(json.dumps(record, sort_keys=True), flush=True)


def ensure_generated() -> None:
    """Runs generate.sh with this interpreter when the generated code is missing or stale."""
    protos = list(PROTO_DIR.glob("meshpad/v1/*.proto"))
    if GEN_MARKER.exists() and all(
        p.stat().st_mtime <= GEN_MARKER.stat().st_mtime for p in protos
    ):
        return
    env = dict(os.environ, PYTHON=sys.executable)
    subprocess.run(
        ["bash", str(HERE / "generate.sh")],
        check=True,
        env=env,
        stdout=sys.stderr,
    )


def check(cond: bool, what: str) -> None:
    if not cond:
        raise CheckFailed(what)


def check_mesh(mesh: Any, what: str) -> None:
    """A non-empty, well-formed triangle mesh."""
    check(mesh.faces > 0, f"{what}: no faces")
    check(len(mesh.indices) % 3 == 0, f"{what}: {len(mesh.indices)} indices")
    check(len(mesh.positions) % 3 == 0, f"{what}: {len(mesh.positions)} coordinates")
    check(
        all(0 <= i < mesh.vertices for i in mesh.indices),
        f"{what}: an index is not below {mesh.vertices} vertices",
    )
    check(all(math.isfinite(x) for x in mesh.positions), f"{what}: non-finite position")


def check_png(data: bytes, what: str, png_signature: bytes) -> None:
    check(data.startswith(png_signature), f"{what}: not a PNG ({data[:8]!r})")


def wait_serving(client: Any, limit_s: float) -> float:
    """Seconds until health says SERVING; the server may still be loading its models."""
    start = time.monotonic()
    while True:
        if client.health(timeout=min(5.0, limit_s)):
            return time.monotonic() - start
        if time.monotonic() - start > limit_s:
            raise CheckFailed(f"not SERVING after {limit_s:.0f} s")
        time.sleep(0.5)


def run(args: argparse.Namespace, summary: dict[str, Any]) -> None:
    """The checks in order; ``summary`` collects the results and names the current step."""
    import grpc

    from meshpad_client import PNG_SIGNATURE, MeshPad, MeshPadError

    sketch = Path(args.sketch).read_bytes()
    import_data = Path(args.import_file).read_bytes()
    import_fmt = Path(args.import_file).suffix.lstrip(".").lower()

    def step(name: str, fn: Callable[[], Any]) -> Any:
        summary["step"] = name
        start = time.monotonic()
        out = fn()
        summary.setdefault("ms", {})[name] = round((time.monotonic() - start) * 1000, 1)
        return out

    with MeshPad(args.target, timeout=args.timeout) as client:
        summary["health_wait_s"] = round(
            step("health", lambda: wait_serving(client, args.health_timeout)), 2
        )

        first = step(
            "generate",
            lambda: client.generate(
                sketch, AZIMUTH, ELEVATION, seed=SEED, candidates=CANDIDATES
            ),
        )
        check_mesh(first.mesh, "generate")
        check_png(first.sketch, "generate sketch", PNG_SIGNATURE)
        summary.update(faces=first.mesh.faces, vertices=first.mesh.vertices)

        again = step(
            "generate_again",
            lambda: client.generate(
                sketch, AZIMUTH, ELEVATION, seed=SEED, candidates=CANDIDATES
            ),
        )
        check(
            again.mesh == first.mesh,
            f"same seed gave another mesh ({again.mesh.faces} faces, "
            f"{first.mesh.faces} before)",
        )

        # The regenerated sketch sent back unchanged is an edit that erases and adds
        # nothing: the mesh must come back as it was.
        edited = step(
            "edit_unchanged",
            lambda: client.edit(
                first.mesh,
                AZIMUTH,
                ELEVATION,
                new_png=first.sketch,
                old_png=first.sketch,
                seed=SEED,
            ),
        )
        check(
            edited.kept_faces == first.mesh.faces,
            f"edit kept {edited.kept_faces} of {first.mesh.faces} faces",
        )
        check(not edited.removed_faces, f"edit removed faces {edited.removed_faces[:8]}")
        check(edited.mesh == first.mesh, "unchanged sketch changed the mesh")
        check_png(edited.sketch, "edit sketch", PNG_SIGNATURE)
        summary["edit_kept_faces"] = edited.kept_faces

        imported = step(
            "import",
            lambda: client.import_file(import_data, import_fmt, AZIMUTH, ELEVATION),
        )
        check_mesh(imported.mesh, f"import of {args.import_file}")
        check_png(imported.sketch, "import sketch", PNG_SIGNATURE)
        summary.update(
            import_format=import_fmt,
            import_faces=imported.mesh.faces,
            import_grid_faces=imported.grid_faces,
        )

        # RenderSketch carries `view` at the top of its request, so the field path the
        # server names is exactly `view.azimuth_deg`.
        def bad_request() -> MeshPadError:
            try:
                client.render_sketch(first.mesh, BAD_AZIMUTH, ELEVATION)
            except MeshPadError as e:
                return e
            raise CheckFailed(f"azimuth {BAD_AZIMUTH} was accepted")

        err = step("bad_request", bad_request)
        check(
            err.code == grpc.StatusCode.INVALID_ARGUMENT,
            f"bad request answered {err.code.name}: {err.message}",
        )
        check(
            err.field == "view.azimuth_deg",
            f"bad request named field {err.field!r}, not 'view.azimuth_deg'",
        )
        summary["bad_request_field"] = err.field


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", required=True, help="orchestrator host:port")
    parser.add_argument("--sketch", required=True, help="PNG line drawing to generate from")
    parser.add_argument("--import-file", required=True, help="mesh file to import")
    parser.add_argument("--timeout", type=float, default=300.0, help="per-call deadline, s")
    parser.add_argument(
        "--health-timeout", type=float, default=60.0, help="longest wait for SERVING, s"
    )
    args = parser.parse_args()

    try:
        for module in ("grpc", "grpc_health", "grpc_status", "grpc_tools"):
            importlib.import_module(module)
    except ImportError as e:
        emit({"ok": False, "skipped": True, "step": "setup", "error": str(e)})
        return EXIT_SKIPPED

    summary: dict[str, Any] = {"target": args.target, "step": "setup"}
    try:
        ensure_generated()
        run(args, summary)
    except Exception as e:  # noqa: BLE001 - every failure is reported the same way
        step = summary["step"]
        emit({"ok": False, "step": step, "error": f"{type(e).__name__}: {e}"})
        print(f"e2e_check failed at {step}: {e}", file=sys.stderr)
        return EXIT_FAILED
    del summary["step"]
    emit({"ok": True, **summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
