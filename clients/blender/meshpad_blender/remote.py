"""The calls the add-on makes, on the numpy-free half of ``meshpad_client``.

``meshpad_client.MeshPad`` hands meshes over as numpy arrays, and a Blender's Python may have
no numpy (Debian's package has none). The add-on needs no arrays: Blender reads and writes
flat buffers (``foreach_get``, ``from_pydata``). So it makes its three calls here, with the
client's wire layer, which imports without numpy: the generated protobuf and gRPC modules,
the targets, credentials and call metadata (``$MESHPAD_TOKEN`` included), the views, the
sampling controls and :class:`~meshpad_client.MeshPadError`. Meshes travel as flat sequences:
``positions`` (x, y, z per vertex, float32 on the wire) and ``indices`` (three per face).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from . import deps


@dataclass
class Mesh:
    """A mesh in MeshPad's frame as flat sequences."""

    positions: Sequence[float]
    indices: Sequence[int]

    @property
    def num_faces(self) -> int:
        return len(self.indices) // 3

    def to_proto(self, types_pb2: Any) -> Any:
        return types_pb2.Mesh(positions=self.positions, indices=self.indices)


@dataclass
class Result:
    """What Generate and Edit answer, as the add-on uses it."""

    mesh: Mesh
    # The sketch regenerated from the mesh (PNG): the old sketch of the next edit.
    sketch: bytes = field(repr=False)
    kept_faces: int
    removed_faces: list[int] = field(repr=False)
    # "model", "library", "library-edit", or None (nothing generated, or not said).
    source: Optional[str]
    # ``meshpad_client.LibraryItem`` (path, sha256, licence, index), or None.
    library_item: Any

    @classmethod
    def from_proto(cls, r: Any) -> Result:
        wire = deps.client().wire
        return cls(
            mesh=Mesh(list(r.mesh.positions), list(r.mesh.indices)),
            sketch=bytes(r.sketch.png),
            kept_faces=int(r.kept_faces),
            removed_faces=list(r.removed_faces),
            source=wire.source_name(r.source),
            library_item=wire.LibraryItem.from_result(r),
        )


class Client:
    """A channel to an orchestrator; :meth:`close` cancels a call in flight."""

    def __init__(self, target: str, timeout: float) -> None:
        mc = deps.client()
        import grpc

        self._mc, self._grpc, self.timeout = mc, grpc, timeout
        self._metadata = mc.wire.call_metadata(None, "interactive")
        address, creds = mc.wire.channel_credentials(target, None)
        options = mc.wire.CHANNEL_OPTIONS
        if creds is None:
            self._channel = grpc.insecure_channel(address, options=options)
        else:
            self._channel = grpc.secure_channel(address, creds, options=options)
        self._stub = mc.pb_grpc.OrchestratorStub(self._channel)

    def close(self) -> None:
        self._channel.close()

    def _call(self, method: Any, request: Any) -> Any:
        try:
            return method(request, timeout=self.timeout, metadata=self._metadata)
        except self._grpc.RpcError as e:
            raise self._mc.MeshPadError.from_rpc_error(e) from None

    def generate(
        self,
        png: bytes,
        view: str,
        *,
        kind: str,
        seed: int,
        candidates: Optional[int],
        max_faces: Optional[int],
        sources: str,
    ) -> Result:
        mc = self._mc
        kinds = {"drawing": mc.types_pb2.SKETCH_KIND_DRAWING, "image": mc.types_pb2.SKETCH_KIND_IMAGE}
        request = mc.pb.GenerateRequest(
            sketch=mc.types_pb2.Sketch(png=png, view=mc.views.to_proto(view), kind=kinds[kind]),
            sampling=mc.wire.sampling(seed, candidates, max_faces, sources),
        )
        return Result.from_proto(self._call(self._stub.Generate, request))

    def edit(
        self,
        mesh: Mesh,
        new: bytes,
        old: Optional[bytes],
        view: str,
        *,
        seed: int,
        candidates: Optional[int],
        max_faces: Optional[int],
        sources: str,
    ) -> Result:
        mc = self._mc
        request = mc.pb.EditRequest(
            mesh=mesh.to_proto(mc.types_pb2),
            view=mc.views.to_proto(view),
            old_sketch=old or b"",
            new_sketch=new,
            sampling=mc.wire.sampling(seed, candidates, max_faces, sources),
        )
        return Result.from_proto(self._call(self._stub.Edit, request))

    def render_sketch(self, mesh: Mesh, view: str) -> bytes:
        mc = self._mc
        request = mc.pb.RenderSketchRequest(
            mesh=mesh.to_proto(mc.types_pb2), view=mc.views.to_proto(view)
        )
        return bytes(self._call(self._stub.RenderSketch, request).png)
