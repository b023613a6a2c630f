"""Failed calls as :class:`MeshPadError`, with the rich error details the server attaches."""

from __future__ import annotations

from typing import Any, Optional

import grpc
from google.rpc import error_details_pb2, status_pb2
from grpc_status import rpc_status


class MeshPadError(Exception):
    """A failed RPC, with the details the server attached.

    ``field`` is the request field a ``google.rpc.BadRequest`` names (INVALID_ARGUMENT), and
    ``retry_after`` the seconds a ``google.rpc.RetryInfo`` asks to wait (RESOURCE_EXHAUSTED
    from an overloaded server).
    """

    def __init__(
        self,
        code: grpc.StatusCode,
        message: str,
        field: Optional[str] = None,
        retry_after: Optional[float] = None,
    ) -> None:
        super().__init__(code, message, field)
        self.code = code
        self.message = message
        self.field = field
        self.retry_after = retry_after

    def __str__(self) -> str:
        where = f" (field {self.field})" if self.field else ""
        return f"{self.code.name}: {self.message}{where}"

    @classmethod
    def from_rpc_error(cls, e: grpc.RpcError) -> MeshPadError:
        """Reads the code, message and rich error details of a failed call."""
        code = e.code() if hasattr(e, "code") else grpc.StatusCode.UNKNOWN
        message = (e.details() if hasattr(e, "details") else None) or str(e)
        trailer = e.trailing_metadata() if hasattr(e, "trailing_metadata") else None
        return cls.from_parts(code, message, trailer, e)

    @classmethod
    def from_parts(
        cls,
        code: grpc.StatusCode,
        message: str,
        trailing_metadata: Any,
        call: Optional[grpc.RpcError] = None,
    ) -> MeshPadError:
        """An error from a call's code, message and trailing metadata."""
        err = cls(code, message)
        for detail in _status_details(trailing_metadata, call):
            if detail.Is(error_details_pb2.BadRequest.DESCRIPTOR):
                bad = error_details_pb2.BadRequest()
                detail.Unpack(bad)
                if bad.field_violations and err.field is None:
                    err.field = bad.field_violations[0].field
            elif detail.Is(error_details_pb2.RetryInfo.DESCRIPTOR):
                retry = error_details_pb2.RetryInfo()
                detail.Unpack(retry)
                err.retry_after = retry.retry_delay.ToTimedelta().total_seconds()
        return err


def _status_details(trailing_metadata: Any, call: Optional[grpc.RpcError]) -> list[Any]:
    """The ``Any`` details of a call's ``grpc-status-details-bin`` trailer, if any.

    ``rpc_status.from_call`` refuses a trailer whose code or message differs from the
    call's; the details are still read then, since they are what names the field.
    """
    status: Optional[status_pb2.Status] = None
    if call is not None and hasattr(call, "trailing_metadata") and hasattr(call, "code"):
        try:
            status = rpc_status.from_call(call)
        except (ValueError, AttributeError, TypeError):
            status = None
    if status is None:
        raw = dict(trailing_metadata or ()).get("grpc-status-details-bin")
        status = status_pb2.Status.FromString(raw) if raw else None
    return list(status.details) if status is not None else []
