"""Requests built from the client's arguments, shared by the blocking and asyncio clients."""

from __future__ import annotations

import os

from typing import Optional

import grpc

from . import views
from ._proto import pb, types_pb2
from .images import SketchLike, sketch_bytes
from .mesh import Mesh

# Results carry a mesh, a sketch and optionally a GLB; gRPC's default 4 MiB is too tight for
# large imports.
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
CHANNEL_OPTIONS = [
    ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
    ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
]

_KINDS = {
    "drawing": types_pb2.SKETCH_KIND_DRAWING,
    "image": types_pb2.SKETCH_KIND_IMAGE,
}


def parse_target(target: str) -> tuple[str, bool]:
    """``(host:port, tls)`` of ``host:port``, ``http://host:port`` or ``https://host:port``
    (the URL form is what ``meshpad --server`` and ``MESHPAD_SERVER`` take)."""
    t = target.strip()
    if t.startswith("https://"):
        return t[len("https://") :].rstrip("/"), True
    if t.startswith("http://"):
        return t[len("http://") :].rstrip("/"), False
    return t, False


PRIORITIES = ("interactive", "batch")


def _read(pem: "Optional[str | bytes | os.PathLike[str]]") -> Optional[bytes]:
    """PEM given as bytes, or the path of a file holding it."""
    if pem is None or isinstance(pem, bytes):
        return pem
    with open(pem, "rb") as f:
        return f.read()


def channel_credentials(
    target: str,
    credentials: Optional[grpc.ChannelCredentials],
    root_certificates: "Optional[str | bytes | os.PathLike[str]]" = None,
    client_cert: "Optional[str | bytes | os.PathLike[str]]" = None,
    client_key: "Optional[str | bytes | os.PathLike[str]]" = None,
) -> tuple[str, Optional[grpc.ChannelCredentials]]:
    """The address to dial and the credentials for it (None: plaintext).

    For an https target: ``credentials`` as given, else TLS verified against
    ``root_certificates`` (PEM bytes or a path; default the system's roots), presenting
    ``client_cert`` and ``client_key`` for mutual TLS when both are given.
    """
    if (client_cert is None) != (client_key is None):
        raise ValueError("client_cert and client_key go together")
    address, tls = parse_target(target)
    if credentials is None and tls:
        credentials = grpc.ssl_channel_credentials(
            root_certificates=_read(root_certificates),
            private_key=_read(client_key),
            certificate_chain=_read(client_cert),
        )
    elif not tls and client_cert is not None:
        raise ValueError("a client certificate needs an https:// target")
    return address, credentials


def call_metadata(token: Optional[str], priority: str) -> tuple[tuple[str, str], ...]:
    """The metadata of every call: the bearer token (``token``, else ``$MESHPAD_TOKEN``)
    and the priority (``interactive`` or ``batch``)."""
    if priority not in PRIORITIES:
        raise ValueError(f"priority is 'interactive' or 'batch', not {priority!r}")
    token = token if token is not None else os.environ.get("MESHPAD_TOKEN")
    md: list[tuple[str, str]] = [("x-meshpad-priority", priority)]
    if token:
        md.append(("authorization", f"Bearer {token.strip()}"))
    return tuple(md)


def sampling(
    seed: int, candidates: Optional[int], max_faces: Optional[int]
) -> types_pb2.Sampling:
    """Sampling controls; unset optionals mean the server's shipped recipe."""
    s = types_pb2.Sampling(seed=seed)
    if candidates is not None:
        s.candidates = candidates
    if max_faces is not None:
        s.max_faces = max_faces
    return s


def generate(
    sketch: SketchLike,
    view: views.ViewLike,
    seed: int,
    candidates: Optional[int],
    max_faces: Optional[int],
    kind: str,
) -> pb.GenerateRequest:
    """A GenerateRequest."""
    if kind not in _KINDS:
        raise ValueError(f"kind is 'drawing' or 'image', not {kind!r}")
    return pb.GenerateRequest(
        sketch=types_pb2.Sketch(
            png=sketch_bytes(sketch), view=views.to_proto(view), kind=_KINDS[kind]
        ),
        sampling=sampling(seed, candidates, max_faces),
    )


def edit(
    mesh: Mesh,
    view: views.ViewLike,
    new: SketchLike,
    old: Optional[SketchLike],
    seed: int,
    candidates: Optional[int],
    max_faces: Optional[int],
) -> pb.EditRequest:
    """An EditRequest; no ``old`` means the mesh's own sketch in ``view``."""
    return pb.EditRequest(
        mesh=mesh.to_proto(),
        view=views.to_proto(view),
        old_sketch=b"" if old is None else sketch_bytes(old),
        new_sketch=sketch_bytes(new),
        sampling=sampling(seed, candidates, max_faces),
    )


def import_file(data: bytes, fmt: str, view: views.ViewLike) -> pb.ImportRequest:
    """An ImportRequest."""
    return pb.ImportRequest(data=data, format=fmt, view=views.to_proto(view))


def render_sketch(mesh: Mesh, view: views.ViewLike) -> pb.RenderSketchRequest:
    """A RenderSketchRequest."""
    return pb.RenderSketchRequest(mesh=mesh.to_proto(), view=views.to_proto(view))
