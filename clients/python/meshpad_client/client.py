"""The blocking client."""

from __future__ import annotations

import os
import time

from typing import Any, Callable, Iterator, Optional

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


class MeshPad:
    """A connection to an orchestrator.

    ``target`` is ``host:port`` or ``http://host:port`` (plaintext) or ``https://host:port``
    (TLS with the system's roots, unless ``credentials`` are given). ``timeout`` is the
    deadline in seconds of every call; generation can take a while on a CPU, hence the
    generous default. With ``retry``, calls the server asks to retry are retried (see
    :class:`Retry`).

    Authentication: ``token`` (default ``$MESHPAD_TOKEN``) goes with every call as
    ``authorization: Bearer ...``; for mutual TLS, ``client_cert`` and ``client_key`` (PEM
    bytes or paths) are presented, the server verified against ``root_certificates``.
    ``priority`` is ``"interactive"`` (someone waits for the answer) or ``"batch"``
    (replays and pipelines, served after interactive work).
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
            self._channel = grpc.insecure_channel(address, options=wire.CHANNEL_OPTIONS)
        else:
            self._channel = grpc.secure_channel(
                address, creds, options=wire.CHANNEL_OPTIONS
            )
        # The generated gRPC module has no annotations (protoc writes none for it).
        self._stub = pb_grpc.OrchestratorStub(self._channel)  # type: ignore[no-untyped-call]
        self._health = health_pb2_grpc.HealthStub(self._channel)

    def close(self) -> None:
        """Closes the channel."""
        self._channel.close()

    def __enter__(self) -> MeshPad:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: Callable[..., Any], request: Any) -> Any:
        # One place turns a failed call into MeshPadError, with the deadline and retries.
        def once() -> Any:
            try:
                return method(
                    request, timeout=self.timeout, metadata=self._metadata
                )
            except grpc.RpcError as e:
                raise MeshPadError.from_rpc_error(e) from None

        return once() if self.retry is None else self.retry.call(once)

    def _stream(self, method: Callable[..., Any], request: Any) -> Iterator[Event]:
        # A stream is retried only before its first message: after it, the caller has
        # already been given part of the answer.
        attempt = 0
        while True:
            call = method(request, timeout=self.timeout, metadata=self._metadata)
            folder, started = Folder(), False
            try:
                for ev in call:
                    started = True
                    out = folder.fold(ev)
                    if out is not None:
                        yield out
                return
            except grpc.RpcError as e:
                err = MeshPadError.from_rpc_error(e)
                wait = None if started or self.retry is None else self.retry.delay(err, attempt)
                if wait is None:
                    raise err from None
                if self.retry is not None and self.retry.on_retry is not None:
                    self.retry.on_retry(err, wait)
                time.sleep(wait)
                attempt += 1
            finally:
                # Leaving the loop early (break, an exception) cancels the call, and the
                # server stops the work.
                call.cancel()

    def health(self, timeout: float = 5.0) -> bool:
        """Whether ``grpc.health.v1`` reports the server (service "") SERVING.

        A server that cannot be reached yet is not serving, so UNAVAILABLE and
        DEADLINE_EXCEEDED give False rather than an error; anything else raises.
        """
        try:
            r = self._health.Check(health_pb2.HealthCheckRequest(service=""), timeout=timeout)
        except grpc.RpcError as e:
            if e.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
                return False
            raise MeshPadError.from_rpc_error(e) from None
        return bool(r.status == health_pb2.HealthCheckResponse.SERVING)

    def generate(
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
        """A mesh from a line drawing (``kind="drawing"``) or a photo or render
        (``kind="image"``) seen from ``view``. The same seed, sketch and models give the
        same mesh.

        ``sources`` is where the candidates may come from: ``"both"`` (the addition model's
        and the server's library items fitted to the sketch, reranked together),
        ``"model"`` or ``"library"``; the result's ``source`` and ``library_item`` say which
        one it was made from."""
        request = requests.generate(sketch, view, seed, candidates, max_faces, kind, sources)
        return Result.from_proto(self._call(self._stub.Generate, request))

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
    ) -> Iterator[Event]:
        """:meth:`generate`, streamed: yields a :class:`Partial` (the leading candidate's
        faces so far, numpy) as faces are generated, then the :class:`Result`, the one
        :meth:`generate` returns for the same arguments. Errors raise :class:`MeshPadError`
        while iterating; stopping early (``break``) cancels the work on the server."""
        request = requests.generate(sketch, view, seed, candidates, max_faces, kind, sources)
        return self._stream(self._stub.GenerateStream, request)

    def edit(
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
        """``mesh`` edited by the difference between sketch ``old`` and ``new``.

        Erased strokes delete faces, new strokes add them, the rest is kept bit for bit.
        No ``old`` means the mesh's own sketch in the view; passing the previous result's
        ``sketch`` saves rendering it again. ``sources`` is :meth:`generate`'s, for the faces
        the drawn strokes add.
        """
        request = requests.edit(mesh, view, new, old, seed, candidates, max_faces, sources)
        return Result.from_proto(self._call(self._stub.Edit, request))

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
    ) -> Iterator[Event]:
        """:meth:`edit`, streamed as :meth:`generate_stream` is; the partial faces are the
        new ones, in ``mesh``'s frame (which faces the edit removes comes with the result)."""
        request = requests.edit(mesh, view, new, old, seed, candidates, max_faces, sources)
        return self._stream(self._stub.EditStream, request)

    def import_file(self, data: bytes, fmt: str, view: ViewLike = DEFAULT_VIEW) -> ImportResult:
        """A mesh file's bytes read into a mesh and its sketch in the given view.

        ``fmt`` is obj, ply, stl, off, gltf or glb (a file name's extension works too).
        """
        request = requests.import_file(data, fmt, view)
        return ImportResult.from_proto(self._call(self._stub.Import, request))

    def render_sketch(self, mesh: Mesh, view: ViewLike = DEFAULT_VIEW) -> bytes:
        """The sketch (PNG) of ``mesh`` in a view, exactly as an edit reads it."""
        request = requests.render_sketch(mesh, view)
        return bytes(self._call(self._stub.RenderSketch, request).png)
