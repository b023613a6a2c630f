#!/usr/bin/env python3
"""End-to-end check of a running orchestrator through the Python client.

Run by the Rust end-to-end tests (tests/tests/clients.rs):

    python3 clients/python/e2e_check.py --target 127.0.0.1:PORT \
        --sketch examples/sketches/chair.png --import-file PATH [--installed] [--overload]

Prints one JSON line on stdout: ``{"ok": true, ...}`` and exits 0, or
``{"ok": false, "step": ..., "error": ...}`` and exits 1. Exits 3 (after a JSON line with
``"skipped": true``) when the client's Python dependencies are not installed, so a caller
can skip rather than fail.

``--installed`` checks the package installed in the running interpreter (run it with
``python -P`` or ``-I`` so this folder is not first on ``sys.path``); without it the
checkout's ``meshpad_client`` beside this file is used. ``--overload`` expects an
orchestrator that admits one call at a time and queues none (``--max-concurrent 1
--max-queue 0``): concurrent asyncio calls must be refused with RetryInfo, and all must
succeed through :class:`Retry`.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

HERE = Path(__file__).resolve().parent

VIEW, SEED, CANDIDATES = "top-front-left", 3, 2
# The generated mesh is edited next, and the deletion model refuses meshes longer than its
# sequence, which the shipped face budget allows.
MAX_FACES = 200
BAD_AZIMUTH = 500.0
# Of the sketch's height, the top share erased (the chair's backrest), as the demo does.
ERASE_TOP = 50 / 128
OVERLOAD_CALLS = 3
EXIT_FAILED, EXIT_SKIPPED = 1, 3


class CheckFailed(Exception):
    """A check that did not hold; the message says what was expected."""


def emit(record: dict[str, Any]) -> None:
    print(json.dumps(record, sort_keys=True), flush=True)


def check(cond: bool, what: str) -> None:
    if not cond:
        raise CheckFailed(what)


def check_mesh(mesh: Any, what: str) -> None:
    """A non-empty, well-formed triangle mesh as numpy arrays."""
    import numpy as np

    check(mesh.num_faces > 0, f"{what}: no faces")
    check(mesh.vertices.dtype == np.float32, f"{what}: vertices are {mesh.vertices.dtype}")
    check(mesh.vertices.shape == (mesh.num_vertices, 3), f"{what}: {mesh.vertices.shape}")
    check(mesh.faces.shape == (mesh.num_faces, 3), f"{what}: faces {mesh.faces.shape}")
    check(
        bool((mesh.faces >= 0).all() and (mesh.faces < mesh.num_vertices).all()),
        f"{what}: an index is not below {mesh.num_vertices} vertices",
    )
    check(bool(np.isfinite(mesh.vertices).all()), f"{what}: non-finite position")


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


def check_erase_edit(before: Any, after: Any) -> None:
    """An erasing edit removed faces and kept every other face and its vertices bit for bit."""
    import numpy as np

    removed = set(after.removed_faces.tolist())
    check(bool(removed), "erasing the backrest removed no faces")
    kept = [f for f in range(before.num_faces) if f not in removed]
    check(after.kept_faces == len(kept), f"kept {after.kept_faces}, expected {len(kept)}")
    vmap = after.vertex_map
    check(len(vmap) == before.num_vertices, f"vertex map of {len(vmap)} entries")
    # The remaining faces come first, in order, through the vertex map.
    want = vmap[before.faces[kept]]
    check(bool((want >= 0).all()), "a kept face lost a vertex")
    check(
        np.array_equal(after.mesh.faces[: len(kept)], want),
        "the kept faces are not first and in order",
    )
    moved = [int(v) for v in np.nonzero(vmap >= 0)[0]]
    check(
        np.array_equal(
            after.mesh.vertices[vmap[moved]].view(np.uint32),
            before.vertices[moved].view(np.uint32),
        ),
        "a kept vertex moved",
    )


def erased_top(png: bytes) -> Any:
    """The sketch with its top rows painted white, as a uint8 RGB array."""
    from meshpad_client import decode_png

    img = decode_png(png).copy()
    img[: round(img.shape[0] * ERASE_TOP)] = 255
    return img


async def overload(args: argparse.Namespace, sketch: bytes) -> dict[str, Any]:
    """Concurrent calls to an orchestrator admitting one: refused with RetryInfo, then all
    served through Retry."""
    import grpc

    from meshpad_client import AsyncMeshPad, MeshPadError, Retry

    async with AsyncMeshPad(args.target, timeout=args.timeout) as client:
        outcomes = await asyncio.gather(
            *(
                client.generate(sketch, VIEW, seed=SEED + i, candidates=1)
                for i in range(OVERLOAD_CALLS)
            ),
            return_exceptions=True,
        )
    refused = [e for e in outcomes if isinstance(e, MeshPadError)]
    others = [e for e in outcomes if isinstance(e, BaseException) and e not in refused]
    check(not others, f"unexpected failures {others}")
    check(bool(refused), f"{OVERLOAD_CALLS} concurrent calls were all admitted")
    for e in refused:
        check(e.code == grpc.StatusCode.RESOURCE_EXHAUSTED, f"refused with {e}")
        check(e.retry_after is not None and e.retry_after > 0, f"no RetryInfo on {e}")

    waits: list[float] = []
    retry = Retry(attempts=50, max_delay=5.0, on_retry=lambda e, w: waits.append(w))
    async with AsyncMeshPad(args.target, timeout=args.timeout, retry=retry) as client:
        results = await asyncio.gather(
            *(
                client.generate(sketch, VIEW, seed=SEED + i, candidates=1)
                for i in range(OVERLOAD_CALLS)
            )
        )
    for r in results:
        check_mesh(r.mesh, "generate through Retry")
    check(bool(waits), "no call was retried")
    return {
        "overload_refused": len(refused),
        "overload_retry_after_s": refused[0].retry_after,
        "overload_retries": len(waits),
    }


def check_partial(p: Any, what: str) -> None:
    """A partial mesh: float32 faces (K, 3, 3), finite, and its soup a valid mesh."""
    import numpy as np

    check(p.faces.dtype == np.float32, f"{what}: faces are {p.faces.dtype}")
    check(p.faces.ndim == 3 and p.faces.shape[1:] == (3, 3), f"{what}: {p.faces.shape}")
    check(0 < p.new <= p.num_faces, f"{what}: {p.new} new of {p.num_faces}")
    check(p.generated >= p.num_faces, f"{what}: {p.generated} generated, {p.num_faces} shown")
    check_mesh(p.mesh, what)


def stream_check(client: Any, sketch: bytes, first: Any) -> dict[str, Any]:
    """generate_stream: partial meshes before the result, the result generate's."""
    from meshpad_client import Partial, Result

    start = time.monotonic()
    first_partial_ms = None
    partials = 0
    last = None
    for ev in client.generate_stream(
        sketch, VIEW, seed=SEED, candidates=CANDIDATES, max_faces=MAX_FACES
    ):
        check(not isinstance(last, Result), "an event after the result")
        if isinstance(ev, Partial):
            if first_partial_ms is None:
                first_partial_ms = round((time.monotonic() - start) * 1000, 1)
            check_partial(ev, "generate_stream partial")
            partials += 1
        last = ev
    check(partials > 0, "no partial mesh before the result")
    check(isinstance(last, Result), f"the stream ended with {type(last).__name__}")
    check(last.mesh == first.mesh, "the streamed result is not generate's")
    return {"stream_partials": partials, "stream_first_partial_ms": first_partial_ms}


async def stream_async(args: argparse.Namespace, sketch: bytes, first: Any) -> dict[str, Any]:
    """AsyncMeshPad.generate_stream to the end, then one left after its first partial (which
    cancels it: the next call is served; with --overload it waits, through Retry, for the
    cancelled stream's place)."""
    from meshpad_client import AsyncMeshPad, Partial, Result, Retry

    retry = Retry(attempts=100, max_delay=1.0)
    async with AsyncMeshPad(args.target, timeout=args.timeout, retry=retry) as client:
        events = [
            ev
            async for ev in client.generate_stream(
                sketch, VIEW, seed=SEED, candidates=CANDIDATES, max_faces=MAX_FACES
            )
        ]
        check(isinstance(events[-1], Result), "the async stream did not end with the result")
        check(events[-1].mesh == first.mesh, "the async streamed result is not generate's")
        check(
            all(isinstance(e, Partial) for e in events[:-1]) and len(events) > 1,
            "no partial mesh before the async result",
        )
        stream = client.generate_stream(sketch, VIEW, seed=SEED + 1, candidates=1)
        async with contextlib.aclosing(stream):
            async for ev in stream:
                check(isinstance(ev, Partial), f"{type(ev).__name__} before any partial")
                break
        after = await client.generate(sketch, VIEW, seed=SEED, candidates=1, max_faces=20)
        check_mesh(after.mesh, "generate after a cancelled stream")
    return {"async_stream_events": len(events)}


def run(args: argparse.Namespace, summary: dict[str, Any]) -> None:
    """The checks in order; ``summary`` collects the results and names the current step."""
    import grpc
    import numpy as np

    import meshpad_client
    from meshpad_client import PNG_SIGNATURE, Mesh, MeshPad, MeshPadError

    where = Path(meshpad_client.__file__).resolve().parent
    summary["client"] = str(where)
    if args.installed:
        check(
            HERE not in where.parents,
            f"meshpad_client came from the checkout ({where}), not the installed package",
        )
    check((where / "py.typed").is_file(), f"no py.typed in {where}")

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
                sketch, VIEW, seed=SEED, candidates=CANDIDATES, max_faces=MAX_FACES
            ),
        )
        check_mesh(first.mesh, "generate")
        check_png(first.sketch, "generate sketch", PNG_SIGNATURE)
        summary.update(faces=first.mesh.num_faces, vertices=first.mesh.num_vertices)

        # The sketch as a uint8 array (RGB) goes in as well as PNG bytes.
        sketch_array = np.asarray(meshpad_client.decode_png(sketch))
        again = step(
            "generate_again",
            lambda: client.generate(
                sketch_array, VIEW, seed=SEED, candidates=CANDIDATES, max_faces=MAX_FACES
            ),
        )
        check(
            again.mesh == first.mesh,
            f"same seed gave another mesh ({again.mesh.num_faces} faces, "
            f"{first.mesh.num_faces} before)",
        )

        # Streamed: partial meshes of the leading candidate, then the same result.
        streamed = step("generate_stream", lambda: stream_check(client, sketch, first))
        summary.update(streamed)
        summary.update(
            step("generate_stream_async", lambda: asyncio.run(stream_async(args, sketch, first)))
        )

        # The regenerated sketch sent back unchanged is an edit that erases and adds
        # nothing: the mesh must come back as it was.
        edited = step(
            "edit_unchanged",
            lambda: client.edit(first.mesh, first.sketch, first.sketch, VIEW, seed=SEED),
        )
        check(
            edited.kept_faces == first.mesh.num_faces,
            f"edit kept {edited.kept_faces} of {first.mesh.num_faces} faces",
        )
        check(edited.removed_faces.size == 0, f"edit removed faces {edited.removed_faces[:8]}")
        check(edited.mesh == first.mesh, "unchanged sketch changed the mesh")
        check_png(edited.sketch, "edit sketch", PNG_SIGNATURE)
        summary["edit_kept_faces"] = edited.kept_faces

        # A mesh built from numpy arrays (a copy of the result's) edited with an erased sketch.
        mine = Mesh(first.mesh.vertices.copy(), first.mesh.faces.astype(np.uint32))
        erased = step(
            "edit_erase",
            lambda: client.edit(mine, erased_top(first.sketch), first.sketch, VIEW, seed=SEED),
        )
        check_erase_edit(first.mesh, erased)
        summary.update(
            erase_removed_faces=int(erased.removed_faces.size),
            erase_faces=erased.mesh.num_faces,
        )

        imported = step(
            "import",
            lambda: client.import_file(import_data, import_fmt, VIEW),
        )
        check_mesh(imported.mesh, f"import of {args.import_file}")
        check_png(imported.sketch, "import sketch", PNG_SIGNATURE)
        summary.update(
            import_format=import_fmt,
            import_faces=imported.mesh.num_faces,
            import_grid_faces=imported.grid_faces,
        )

        # RenderSketch carries `view` at the top of its request, so the field path the
        # server names is exactly `view.azimuth_deg`.
        def bad_request() -> MeshPadError:
            try:
                client.render_sketch(first.mesh, (BAD_AZIMUTH, 30.0))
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

    if args.overload:
        summary.update(step("overload", lambda: asyncio.run(overload(args, sketch))))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", required=True, help="orchestrator host:port")
    parser.add_argument("--sketch", required=True, help="PNG line drawing to generate from")
    parser.add_argument("--import-file", required=True, help="mesh file to import")
    parser.add_argument("--timeout", type=float, default=300.0, help="per-call deadline, s")
    parser.add_argument(
        "--health-timeout", type=float, default=60.0, help="longest wait for SERVING, s"
    )
    parser.add_argument(
        "--installed", action="store_true", help="check the installed package, not the checkout"
    )
    parser.add_argument(
        "--overload", action="store_true", help="check refusals and Retry (see the docs)"
    )
    args = parser.parse_args()

    if not args.installed:
        sys.path.insert(0, str(HERE))
    try:
        for module in ("grpc", "grpc_health", "grpc_status", "numpy", "PIL"):
            importlib.import_module(module)
    except ImportError as e:
        emit({"ok": False, "skipped": True, "step": "setup", "error": str(e)})
        return EXIT_SKIPPED

    summary: dict[str, Any] = {"target": args.target, "step": "setup"}
    try:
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
