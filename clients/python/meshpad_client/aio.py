"""The asyncio client (``grpc.aio``): the calls of :class:`~meshpad_client.MeshPad`, awaited.

Many requests can be in flight on one channel from one event loop, which is how a pipeline
feeds an orchestrator that runs several at once.
"""

from __future__ import annotations

import asyncio
import os

from typing import Any, AsyncGenerator, Callable, Optional

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from . import requests, wire
from ._proto import pb_grpc
from .errors import MeshPadError
from .images import SketchLike
from .mesh import ImportResult, Mesh, Result
from .retry import Retry
from .stream import Event, Folder
from .views import DEFAULT_VIEW, ViewLike


class AsyncMeshPad:
    """An asyncio connection to an orchestrator; the arguments are :class:`MeshPad`'s.

    Use it as ``async with AsyncMeshPad(target) as mp:`` (or call :meth:`close`).
    """

    def __init__(
        self,
        target: str,
        timeout: float = 300.0,
        retry: Optional[Retry] = None,
        credentials: Optional[grpc.ChannelCredentials] = None,
        token: Optional[str] = None,
        priority: str = "interactive",
        root_certificates: "Optional[str | bytes | os.PathLike[str]]" = None,
        client_cert: "Optional[str | bytes | os.PathLike[str]]" = None,
        client_key: "Optional[str | bytes | os.PathLike[str]]" = None,
    ) -> None:
        self.target = target
        self.timeout = timeout
        self.retry = retry
        # Kept out of repr and logs: only the metadata holds the token.
        self._metadata = wire.call_metadata(token, priority)
        address, creds = wire.channel_credentials(
            target, credentials, root_certificates, client_cert, client_key
        )
        if creds is None:
            self._channel = grpc.aio.insecure_channel(address, options=wire.CHANNEL_OPTIONS)
        else:
            self._channel = grpc.aio.secure_channel(
                address, creds, options=wire.CHANNEL_OPTIONS
            )
        # The generated gRPC module has no annotations (protoc writes none for it).
        self._stub = pb_grpc.OrchestratorStub(self._channel)  # type: ignore[no-untyped-call]
        self._health = health_pb2_grpc.HealthStub(self._channel)

    async def close(self) -> None:
        """Closes the channel."""
        await self._channel.close()

    async def __aenter__(self) -> AsyncMeshPad:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _call(self, method: Callable[..., Any], request: Any) -> Any:
        async def once() -> Any:
            try:
                return await method(
                    request, timeout=self.timeout, metadata=self._metadata
                )
            except grpc.aio.AioRpcError as e:
                raise MeshPadError.from_rpc_error(e) from None

        return await (once() if self.retry is None else self.retry.call_async(once))

    async def _stream(
        self, method: Callable[..., Any], request: Any
    ) -> AsyncGenerator[Event, None]:
        # Retried only before the first message, as MeshPad's streams are.
        attempt = 0
        while True:
            call = method(request, timeout=self.timeout, metadata=self._metadata)
            folder, started = Folder(), False
            try:
                async for ev in call:
                    started = True
                    out = folder.fold(ev)
                    if out is not None:
                        yield out
                return
            except grpc.aio.AioRpcError as e:
                err = MeshPadError.from_rpc_error(e)
                wait = None if started or self.retry is None else self.retry.delay(err, attempt)
                if wait is None:
                    raise err from None
                if self.retry is not None and self.retry.on_retry is not None:
                    self.retry.on_retry(err, wait)
                await asyncio.sleep(wait)
                attempt += 1
            finally:
                call.cancel()

    async def health(self, timeout: float = 5.0) -> bool:
        """Whether ``grpc.health.v1`` reports the server SERVING (False while unreachable)."""
        try:
            r = await self._health.Check(
                health_pb2.HealthCheckRequest(service=""), timeout=timeout
            )
        except grpc.aio.AioRpcError as e:
            if e.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
                return False
            raise MeshPadError.from_rpc_error(e) from None
        return bool(r.status == health_pb2.HealthCheckResponse.SERVING)

    async def generate(
        self,
        sketch: SketchLike,
        view: ViewLike = DEFAULT_VIEW,
        *,
        seed: int = 0,
        candidates: Optional[int] = None,
        max_faces: Optional[int] = None,
        kind: str = "drawing",
        sources: "str | None" = None,
    ) -> Result:
        """See :meth:`MeshPad.generate`."""
        request = requests.generate(sketch, view, seed, candidates, max_faces, kind, sources)
        return Result.from_proto(await self._call(self._stub.Generate, request))

    def generate_stream(
        self,
        sketch: SketchLike,
        view: ViewLike = DEFAULT_VIEW,
        *,
        seed: int = 0,
        candidates: Optional[int] = None,
        max_faces: Optional[int] = None,
        kind: str = "drawing",
        sources: "str | None" = None,
    ) -> AsyncGenerator[Event, None]:
        """See :meth:`MeshPad.generate_stream`; iterate with ``async for``."""
        request = requests.generate(sketch, view, seed, candidates, max_faces, kind, sources)
        return self._stream(self._stub.GenerateStream, request)

    async def edit(
        self,
        mesh: Mesh,
        new: SketchLike,
        old: Optional[SketchLike] = None,
        view: ViewLike = DEFAULT_VIEW,
        *,
        seed: int = 0,
        candidates: Optional[int] = None,
        max_faces: Optional[int] = None,
        sources: "str | None" = None,
    ) -> Result:
        """See :meth:`MeshPad.edit`."""
        request = requests.edit(mesh, view, new, old, seed, candidates, max_faces, sources)
        return Result.from_proto(await self._call(self._stub.Edit, request))

    def edit_stream(
        self,
        mesh: Mesh,
        new: SketchLike,
        old: Optional[SketchLike] = None,
        view: ViewLike = DEFAULT_VIEW,
        *,
        seed: int = 0,
        candidates: Optional[int] = None,
        max_faces: Optional[int] = None,
        sources: "str | None" = None,
    ) -> AsyncGenerator[Event, None]:
        """See :meth:`MeshPad.edit_stream`; iterate with ``async for``."""
        request = requests.edit(mesh, view, new, old, seed, candidates, max_faces, sources)
        return self._stream(self._stub.EditStream, request)

    async def import_file(
        self, data: bytes, fmt: str, view: ViewLike = DEFAULT_VIEW
    ) -> ImportResult:
        """See :meth:`MeshPad.import_file`."""
        request = requests.import_file(data, fmt, view)
        return ImportResult.from_proto(await self._call(self._stub.Import, request))

    async def render_sketch(self, mesh: Mesh, view: ViewLike = DEFAULT_VIEW) -> bytes:
        """See :meth:`MeshPad.render_sketch`."""
        request = requests.render_sketch(mesh, view)
        return bytes((await self._call(self._stub.RenderSketch, request)).png)
