from . import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class FinishReason(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    FINISH_REASON_UNSPECIFIED: _ClassVar[FinishReason]
    FINISH_REASON_EOS: _ClassVar[FinishReason]
    FINISH_REASON_FACE_LIMIT: _ClassVar[FinishReason]
    FINISH_REASON_MAX_LENGTH: _ClassVar[FinishReason]
    FINISH_REASON_NON_FINITE: _ClassVar[FinishReason]
FINISH_REASON_UNSPECIFIED: FinishReason
FINISH_REASON_EOS: FinishReason
FINISH_REASON_FACE_LIMIT: FinishReason
FINISH_REASON_MAX_LENGTH: FinishReason
FINISH_REASON_NON_FINITE: FinishReason

class CandidateSampling(_message.Message):
    __slots__ = ("seed", "temperature", "top_k", "top_p")
    SEED_FIELD_NUMBER: _ClassVar[int]
    TEMPERATURE_FIELD_NUMBER: _ClassVar[int]
    TOP_K_FIELD_NUMBER: _ClassVar[int]
    TOP_P_FIELD_NUMBER: _ClassVar[int]
    seed: int
    temperature: float
    top_k: int
    top_p: float
    def __init__(self, seed: _Optional[int] = ..., temperature: _Optional[float] = ..., top_k: _Optional[int] = ..., top_p: _Optional[float] = ...) -> None: ...

class AdditionRequest(_message.Message):
    __slots__ = ("kept", "strokes", "view", "candidates", "use_speculator", "max_faces", "min_new_tokens", "silhouette_margin_px", "silhouette_faces", "enough")
    KEPT_FIELD_NUMBER: _ClassVar[int]
    STROKES_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    USE_SPECULATOR_FIELD_NUMBER: _ClassVar[int]
    MAX_FACES_FIELD_NUMBER: _ClassVar[int]
    MIN_NEW_TOKENS_FIELD_NUMBER: _ClassVar[int]
    SILHOUETTE_MARGIN_PX_FIELD_NUMBER: _ClassVar[int]
    SILHOUETTE_FACES_FIELD_NUMBER: _ClassVar[int]
    ENOUGH_FIELD_NUMBER: _ClassVar[int]
    kept: _types_pb2.GridMesh
    strokes: _types_pb2.StrokePlanes
    view: _types_pb2.View
    candidates: _containers.RepeatedCompositeFieldContainer[CandidateSampling]
    use_speculator: bool
    max_faces: int
    min_new_tokens: int
    silhouette_margin_px: int
    silhouette_faces: bool
    enough: int
    def __init__(self, kept: _Optional[_Union[_types_pb2.GridMesh, _Mapping]] = ..., strokes: _Optional[_Union[_types_pb2.StrokePlanes, _Mapping]] = ..., view: _Optional[_Union[_types_pb2.View, _Mapping]] = ..., candidates: _Optional[_Iterable[_Union[CandidateSampling, _Mapping]]] = ..., use_speculator: _Optional[bool] = ..., max_faces: _Optional[int] = ..., min_new_tokens: _Optional[int] = ..., silhouette_margin_px: _Optional[int] = ..., silhouette_faces: _Optional[bool] = ..., enough: _Optional[int] = ...) -> None: ...

class Candidate(_message.Message):
    __slots__ = ("tokens", "finish", "dropped", "steps")
    TOKENS_FIELD_NUMBER: _ClassVar[int]
    FINISH_FIELD_NUMBER: _ClassVar[int]
    DROPPED_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    tokens: _containers.RepeatedScalarFieldContainer[int]
    finish: FinishReason
    dropped: bool
    steps: int
    def __init__(self, tokens: _Optional[_Iterable[int]] = ..., finish: _Optional[_Union[FinishReason, str]] = ..., dropped: _Optional[bool] = ..., steps: _Optional[int] = ...) -> None: ...

class DecodeStats(_message.Message):
    __slots__ = ("tokens", "steps", "seconds", "prefill_seconds", "first_face_seconds")
    TOKENS_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    PREFILL_SECONDS_FIELD_NUMBER: _ClassVar[int]
    FIRST_FACE_SECONDS_FIELD_NUMBER: _ClassVar[int]
    tokens: int
    steps: int
    seconds: float
    prefill_seconds: float
    first_face_seconds: float
    def __init__(self, tokens: _Optional[int] = ..., steps: _Optional[int] = ..., seconds: _Optional[float] = ..., prefill_seconds: _Optional[float] = ..., first_face_seconds: _Optional[float] = ...) -> None: ...

class AdditionResponse(_message.Message):
    __slots__ = ("candidates", "stats")
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    STATS_FIELD_NUMBER: _ClassVar[int]
    candidates: _containers.RepeatedCompositeFieldContainer[Candidate]
    stats: DecodeStats
    def __init__(self, candidates: _Optional[_Iterable[_Union[Candidate, _Mapping]]] = ..., stats: _Optional[_Union[DecodeStats, _Mapping]] = ...) -> None: ...

class FaceGenerated(_message.Message):
    __slots__ = ("candidate", "vertices")
    CANDIDATE_FIELD_NUMBER: _ClassVar[int]
    VERTICES_FIELD_NUMBER: _ClassVar[int]
    candidate: int
    vertices: bytes
    def __init__(self, candidate: _Optional[int] = ..., vertices: _Optional[bytes] = ...) -> None: ...

class Progress(_message.Message):
    __slots__ = ("tokens", "faces", "finished")
    TOKENS_FIELD_NUMBER: _ClassVar[int]
    FACES_FIELD_NUMBER: _ClassVar[int]
    FINISHED_FIELD_NUMBER: _ClassVar[int]
    tokens: int
    faces: int
    finished: int
    def __init__(self, tokens: _Optional[int] = ..., faces: _Optional[int] = ..., finished: _Optional[int] = ...) -> None: ...

class AdditionEvent(_message.Message):
    __slots__ = ("face", "progress", "done")
    FACE_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    face: FaceGenerated
    progress: Progress
    done: AdditionResponse
    def __init__(self, face: _Optional[_Union[FaceGenerated, _Mapping]] = ..., progress: _Optional[_Union[Progress, _Mapping]] = ..., done: _Optional[_Union[AdditionResponse, _Mapping]] = ...) -> None: ...
