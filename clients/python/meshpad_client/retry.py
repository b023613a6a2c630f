"""Retrying calls the server asks to retry.

An overloaded orchestrator answers RESOURCE_EXHAUSTED with a ``google.rpc.RetryInfo``
saying how long to wait; :class:`Retry` waits exactly that (capped at ``max_delay``). A
server that cannot be reached (UNAVAILABLE) is retried with exponential backoff. Nothing
else is retried: RESOURCE_EXHAUSTED without RetryInfo is a limit of the request itself (a
message over the size limit), and every other code says the request is wrong.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Awaitable, Callable, Optional, TypeVar

import grpc

from .errors import MeshPadError

T = TypeVar("T")


@dataclass(frozen=True)
class Retry:
    """How often and how long to retry; ``attempts`` counts the first call."""

    attempts: int = 5
    # First wait after UNAVAILABLE; each further one doubles it.
    backoff: float = 0.5
    max_delay: float = 30.0
    # Waits taken, in seconds (for logs and tests).
    on_retry: Optional[Callable[[MeshPadError, float], None]] = field(default=None)

    def delay(self, err: MeshPadError, attempt: int) -> Optional[float]:
        """Seconds to wait before the next try after ``err`` on try ``attempt`` (0-based),
        or None when it is not to be retried."""
        if attempt + 1 >= self.attempts:
            return None
        if err.code == grpc.StatusCode.RESOURCE_EXHAUSTED and err.retry_after is not None:
            return min(max(err.retry_after, 0.0), self.max_delay)
        if err.code == grpc.StatusCode.UNAVAILABLE:
            return min(self.backoff * (2**attempt), self.max_delay)
        return None

    def call(self, fn: Callable[[], T]) -> T:
        """``fn()``, tried again while it raises a retryable :class:`MeshPadError`."""
        attempt = 0
        while True:
            try:
                return fn()
            except MeshPadError as err:
                wait = self.delay(err, attempt)
                if wait is None:
                    raise
                if self.on_retry is not None:
                    self.on_retry(err, wait)
                time.sleep(wait)
                attempt += 1

    async def call_async(self, fn: Callable[[], Awaitable[T]]) -> T:
        """``await fn()``, tried again while it raises a retryable :class:`MeshPadError`."""
        attempt = 0
        while True:
            try:
                return await fn()
            except MeshPadError as err:
                wait = self.delay(err, attempt)
                if wait is None:
                    raise
                if self.on_retry is not None:
                    self.on_retry(err, wait)
                await asyncio.sleep(wait)
                attempt += 1
