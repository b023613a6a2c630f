"""GenerateStream and EditStream as the clients yield them: :class:`Partial` meshes of the
leading candidate as its faces are generated, then the :class:`~meshpad_client.Result`.

The leading candidate is the one with the most faces so far (the server switches only when
another has clearly more); the result is the candidate reranking picks once all are done, so
the last partial mesh is a preview, not necessarily the result's new faces. Partial faces are
in the result's frame, placed exactly where the result puts its new vertices: draw them with
the same transform as the result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np
from numpy.typing import NDArray

from .mesh import Mesh, Result


@dataclass
class Partial:
    """The leading candidate's faces so far, after one message of the stream."""

    # The candidate the faces are of.
    candidate: int
    # True when the lead changed with this message: ``faces`` no longer extends the last
    # partial's faces (a client replaces what it drew).
    reset: bool
    # Every face of ``candidate`` streamed so far, float32 ``(K, 3, 3)``: face, corner, xyz.
    faces: NDArray[np.float32] = field(repr=False)
    # How many of ``faces`` this message brought (the last ``new`` rows).
    new: int
    # Faces generated so far over every candidate, and how many candidates have any.
    generated: int
    candidates: int

    @property
    def num_faces(self) -> int:
        """Faces of the leading candidate so far."""
        return int(self.faces.shape[0])

    @property
    def mesh(self) -> Mesh:
        """``faces`` as a triangle soup: three vertices per face, not welded."""
        k = self.num_faces
        return Mesh(self.faces.reshape(-1, 3), np.arange(3 * k, dtype=np.int64).reshape(k, 3))


Event = Union[Partial, Result]


class Folder:
    """Turns the stream's messages into what the clients yield, keeping the faces shown."""

    def __init__(self) -> None:
        self._faces: NDArray[np.float32] = np.zeros((0, 3, 3), dtype=np.float32)
        self._generated = 0
        self._candidates = 0

    def fold(self, ev: object) -> Optional[Event]:
        """The event to yield for message ``ev``, if any (progress only updates counts)."""
        kind = ev.WhichOneof("event")  # type: ignore[attr-defined]
        if kind == "progress":
            self._generated = int(ev.progress.faces)  # type: ignore[attr-defined]
            self._candidates = int(ev.progress.candidates)  # type: ignore[attr-defined]
            return None
        if kind == "faces":
            f = ev.faces  # type: ignore[attr-defined]
            new = np.array(f.positions, dtype=np.float32).reshape(-1, 3, 3)
            self._faces = new if f.reset else np.concatenate([self._faces, new])
            return Partial(
                candidate=int(f.candidate),
                reset=bool(f.reset),
                faces=self._faces,
                new=int(new.shape[0]),
                generated=self._generated,
                candidates=self._candidates,
            )
        if kind == "result":
            return Result.from_proto(ev.result)  # type: ignore[attr-defined]
        return None
