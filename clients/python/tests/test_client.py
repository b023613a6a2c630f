"""Unit tests of the Python client that need no server: the requests its calls build, the
results it reads, and the blocking and asyncio clients' agreement.

    python3 -m unittest discover -s clients/python/tests     # or: python3 -m pytest clients/python/tests

tests/tests/clients.rs runs them with the first form (the client's requirements installed).
"""

from __future__ import annotations

import asyncio
import inspect
import os
import subprocess
import sys
import textwrap
import unittest
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402

from meshpad_client import (  # noqa: E402
    SOURCES,
    AsyncMeshPad,
    LibraryItem,
    Mesh,
    MeshPad,
    Result,
    pb,
    types_pb2,
)
from meshpad_client import requests  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n not decoded here"
TRIANGLE = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])


def edit_result(**fields: Any) -> types_pb2.EditResult:
    return types_pb2.EditResult(
        mesh=TRIANGLE.to_proto(),
        sketch=types_pb2.Sketch(png=PNG),
        kept_faces=1,
        vertex_map=[0, 1, 2],
        **fields,
    )


class FakeStub:
    """Records the request of each unary call and answers one EditResult."""

    def __init__(self, answer: types_pb2.EditResult, awaitable: bool = False) -> None:
        self.requests: list[tuple[str, Any]] = []
        self.answer = answer
        self.awaitable = awaitable

    def __getattr__(self, method: str) -> Any:
        def call(request: Any, timeout: float, metadata: Any) -> Any:
            self.requests.append((method, request))
            if not self.awaitable:
                return self.answer

            async def answer() -> types_pb2.EditResult:
                return self.answer

            return answer()

        return call


class Requests(unittest.TestCase):
    def test_sources_default_to_the_servers_recipe(self) -> None:
        r = requests.generate(PNG, "top-front", 3, None, None, "drawing")
        self.assertEqual(r.sampling.sources, types_pb2.CANDIDATE_SOURCES_UNSPECIFIED)
        e = requests.edit(TRIANGLE, "top-front", PNG, None, 3, None, None)
        self.assertEqual(e.sampling.sources, types_pb2.CANDIDATE_SOURCES_UNSPECIFIED)

    def test_each_source_has_its_wire_value(self) -> None:
        want = {
            "both": types_pb2.CANDIDATE_SOURCES_BOTH,
            "model": types_pb2.CANDIDATE_SOURCES_MODEL,
            "library": types_pb2.CANDIDATE_SOURCES_LIBRARY,
        }
        self.assertEqual(SOURCES, tuple(want))
        for name, value in want.items():
            r = requests.generate(PNG, "top-front", 0, 2, 50, "drawing", name)
            self.assertEqual(r.sampling.sources, value, name)
            self.assertEqual((r.sampling.candidates, r.sampling.max_faces), (2, 50))
            e = requests.edit(TRIANGLE, "top-front", PNG, PNG, 0, None, None, name)
            self.assertEqual(e.sampling.sources, value, name)

    def test_an_unknown_source_is_refused_before_any_call(self) -> None:
        for bad in ("models", "", "BOTH", 1):
            with self.assertRaisesRegex(ValueError, "sources is 'both', 'model' or 'library'"):
                requests.generate(PNG, "top-front", 0, None, None, "drawing", bad)  # type: ignore[arg-type]


class Results(unittest.TestCase):
    def test_source_names(self) -> None:
        for value, name in [
            (types_pb2.SOURCE_UNSPECIFIED, None),
            (types_pb2.SOURCE_MODEL, "model"),
            (types_pb2.SOURCE_LIBRARY, "library"),
            (types_pb2.SOURCE_LIBRARY_EDIT, "library-edit"),
        ]:
            r = Result.from_proto(edit_result(source=value))
            self.assertEqual(r.source, name)
            self.assertIsNone(r.library_item)
        # A value this client does not know yet: None, the number still in raw.
        r = Result.from_proto(edit_result(source=9))
        self.assertIsNone(r.source)
        self.assertEqual(r.raw.source, 9)

    def test_library_item(self) -> None:
        item = types_pb2.LibraryItem(
            path="chairs/ladder-back.glb", sha256="ab" * 32, licence="CC0-1.0", index=7
        )
        r = Result.from_proto(edit_result(source=types_pb2.SOURCE_LIBRARY, library_item=item))
        self.assertEqual(r.source, "library")
        self.assertEqual(
            r.library_item,
            LibraryItem(path="chairs/ladder-back.glb", sha256="ab" * 32, licence="CC0-1.0", index=7),
        )
        # Index 0 and no licence are still an item: presence, not the values, says so.
        r = Result.from_proto(
            edit_result(
                source=types_pb2.SOURCE_LIBRARY_EDIT,
                library_item=types_pb2.LibraryItem(path="a.obj", sha256="00" * 32),
            )
        )
        self.assertEqual(r.source, "library-edit")
        self.assertEqual(r.library_item, LibraryItem("a.obj", "00" * 32, "", 0))

    def test_the_rest_of_the_result_is_unchanged(self) -> None:
        r = Result.from_proto(edit_result(removed_faces=[4, 5]))
        self.assertEqual(r.mesh, TRIANGLE)
        self.assertEqual(r.sketch, PNG)
        self.assertEqual(r.kept_faces, 1)
        np.testing.assert_array_equal(r.removed_faces, [4, 5])
        np.testing.assert_array_equal(r.vertex_map, [0, 1, 2])


class Clients(unittest.TestCase):
    """The calls send ``sources`` and read ``source`` the same way, blocking and awaited."""

    answer = edit_result(
        source=types_pb2.SOURCE_LIBRARY,
        library_item=types_pb2.LibraryItem(path="lamp.ply", sha256="cd" * 32, index=2),
    )

    def test_the_blocking_client(self) -> None:
        with MeshPad("127.0.0.1:1") as mp:  # never dialled: the stub is a fake
            stub = FakeStub(self.answer)
            mp._stub = stub
            r = mp.generate(PNG, "top-front", seed=4, sources="library")
            self.assertEqual((r.source, r.library_item.path if r.library_item else None), ("library", "lamp.ply"))
            mp.edit(TRIANGLE, PNG, view="top-front", sources="model")
            mp.generate(PNG)
        (m1, g), (m2, e), (_, g2) = stub.requests
        self.assertEqual((m1, m2), ("Generate", "Edit"))
        self.assertIsInstance(g, pb.GenerateRequest)
        self.assertEqual(g.sampling.sources, types_pb2.CANDIDATE_SOURCES_LIBRARY)
        self.assertEqual(e.sampling.sources, types_pb2.CANDIDATE_SOURCES_MODEL)
        self.assertEqual(g2.sampling.sources, types_pb2.CANDIDATE_SOURCES_UNSPECIFIED)

    def test_the_asyncio_client(self) -> None:
        async def run() -> tuple[FakeStub, Result]:
            async with AsyncMeshPad("127.0.0.1:1") as mp:
                stub = FakeStub(self.answer, awaitable=True)
                mp._stub = stub
                r = await mp.generate(PNG, "top-front", seed=4, sources="library")
                await mp.edit(TRIANGLE, PNG, view="top-front", sources="model")
                return stub, r

        stub, r = asyncio.run(run())
        self.assertEqual(r.source, "library")
        self.assertEqual(r.library_item, LibraryItem("lamp.ply", "cd" * 32, "", 2))
        (_, g), (_, e) = stub.requests
        self.assertEqual(g.sampling.sources, types_pb2.CANDIDATE_SOURCES_LIBRARY)
        self.assertEqual(e.sampling.sources, types_pb2.CANDIDATE_SOURCES_MODEL)

    def test_both_clients_take_the_same_arguments(self) -> None:
        for name in ("generate", "generate_stream", "edit", "edit_stream", "import_file", "render_sketch"):
            blocking = inspect.signature(getattr(MeshPad, name)).parameters
            awaited = inspect.signature(getattr(AsyncMeshPad, name)).parameters
            self.assertEqual(
                [(p.name, p.kind, p.default) for p in blocking.values()],
                [(p.name, p.kind, p.default) for p in awaited.values()],
                name,
            )
        for name in ("generate", "generate_stream", "edit", "edit_stream"):
            self.assertEqual(inspect.signature(getattr(MeshPad, name)).parameters["sources"].default, None)


class WithoutNumpy(unittest.TestCase):
    def test_the_wire_layer_imports_without_numpy(self) -> None:
        code = textwrap.dedent(
            """
            import sys
            sys.modules["numpy"] = None  # import numpy now raises ImportError
            import meshpad_client as mc
            from meshpad_client import wire, MeshPadError, Retry, types_pb2, pb, pb_grpc
            s = wire.sampling(1, None, 5, "library")
            assert s.sources == types_pb2.CANDIDATE_SOURCES_LIBRARY, s
            assert mc.views.to_proto("top-left").azimuth_deg == -90.0
            try:
                from meshpad_client import MeshPad
            except ImportError as e:
                assert "needs numpy" in str(e), e
            else:
                raise AssertionError("MeshPad imported without numpy")
            print("ok")
            """
        )
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=HERE.parent,
            env={**os.environ, "PYTHONPATH": str(HERE.parent)},
            capture_output=True,
            text=True,
        )
        self.assertEqual((out.returncode, out.stdout.strip()), (0, "ok"), out.stderr)


if __name__ == "__main__":
    unittest.main()
