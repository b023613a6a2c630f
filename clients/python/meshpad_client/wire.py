"""The half of the client that needs no numpy: targets, credentials and call metadata, the
sampling controls of a request, and what a result says about where its geometry came from.

:class:`~meshpad_client.MeshPad` builds on it; so does the Blender add-on, whose Blender may
have no numpy (Debian's has none): with ``_proto``, ``errors``, ``retry`` and ``views`` this
module imports without numpy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Optional

import grpc

from ._proto import types_pb2

# Results carry a mesh, a sketch and optionally a GLB; gRPC's default 4 MiB is too tight for
# large imports.
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
CHANNEL_OPTIONS = [
    ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
    ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
]

PRIORITIES = ("interactive", "batch")

# The ``sources`` a generation may draw its candidates from (``Sampling.sources``).
_SOURCES = {
    "both": types_pb2.CANDIDATE_SOURCES_BOTH,
    "model": types_pb2.CANDIDATE_SOURCES_MODEL,
    "library": types_pb2.CANDIDATE_SOURCES_LIBRARY,
}
SOURCES = tuple(_SOURCES)
"""The values of the ``sources`` keyword: ``"both"`` (the addition model's candidates and
the library's fitted items, reranked together), ``"model"`` or ``"library"``; ``None`` (the
default) leaves it to the server's shipped recipe (the model)."""

# Where a result's new geometry came from (``EditResult.source``), as the client names it.
_SOURCE_NAMES: dict[int, str] = {
    types_pb2.SOURCE_MODEL: "model",
    types_pb2.SOURCE_LIBRARY: "library",
    types_pb2.SOURCE_LIBRARY_EDIT: "library-edit",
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


def candidate_sources(sources: "str | None") -> "types_pb2.CandidateSources":
    """The wire value of a ``sources`` keyword (one of :data:`SOURCES`; ``None``: the
    server's shipped default, the model)."""
    if sources is None:
        return types_pb2.CANDIDATE_SOURCES_UNSPECIFIED
    value = _SOURCES.get(sources) if isinstance(sources, str) else None
    if value is None:
        raise ValueError(f"sources is 'both', 'model' or 'library', not {sources!r}")
    return value


def sampling(
    seed: int,
    candidates: Optional[int],
    max_faces: Optional[int],
    sources: "str | None" = None,
) -> types_pb2.Sampling:
    """Sampling controls; unset optionals mean the server's shipped recipe."""
    s = types_pb2.Sampling(seed=seed, sources=candidate_sources(sources))
    if candidates is not None:
        s.candidates = candidates
    if max_faces is not None:
        s.max_faces = max_faces
    return s


def source_name(source: int) -> Optional[str]:
    """``"model"``, ``"library"`` or ``"library-edit"`` for a result's ``source``; None when
    nothing was generated (a deletion, an edit with no drawn strokes), when the server does
    not say (one older than the field), or for a value this client does not know (the
    number is in the result's ``raw.source``)."""
    return _SOURCE_NAMES.get(source)


@dataclass(frozen=True)
class LibraryItem:
    """The library item a result was made from, and its provenance."""

    # Its file's path relative to the folder the library was built from.
    path: str
    # SHA-256 of the file's bytes, lower-case hex.
    sha256: str
    # The licence or note from the file's sidecar ("" when none was given).
    licence: str
    # Its position in the library.
    index: int

    @classmethod
    def from_result(cls, r: Any) -> Optional[LibraryItem]:
        """The item of an ``EditResult``, or None when the result was not made from one."""
        if not r.HasField("library_item"):
            return None
        item = r.library_item
        return cls(
            path=item.path, sha256=item.sha256, licence=item.licence, index=int(item.index)
        )
