from . import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class GenerateRequest(_message.Message):
    __slots__ = ("sketch", "sampling", "output")
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    SAMPLING_FIELD_NUMBER: _ClassVar[int]
    OUTPUT_FIELD_NUMBER: _ClassVar[int]
    sketch: _types_pb2.Sketch
    sampling: _types_pb2.Sampling
    output: _types_pb2.OutputOptions
    def __init__(self, sketch: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., sampling: _Optional[_Union[_types_pb2.Sampling, _Mapping]] = ..., output: _Optional[_Union[_types_pb2.OutputOptions, _Mapping]] = ...) -> None: ...

class EditRequest(_message.Message):
    __slots__ = ("mesh", "view", "old_sketch", "new_sketch", "sampling", "output", "deletion_rule")
    MESH_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    OLD_SKETCH_FIELD_NUMBER: _ClassVar[int]
    NEW_SKETCH_FIELD_NUMBER: _ClassVar[int]
    SAMPLING_FIELD_NUMBER: _ClassVar[int]
    OUTPUT_FIELD_NUMBER: _ClassVar[int]
    DELETION_RULE_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    view: _types_pb2.View
    old_sketch: bytes
    new_sketch: bytes
    sampling: _types_pb2.Sampling
    output: _types_pb2.OutputOptions
    deletion_rule: str
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., view: _Optional[_Union[_types_pb2.View, _Mapping]] = ..., old_sketch: _Optional[bytes] = ..., new_sketch: _Optional[bytes] = ..., sampling: _Optional[_Union[_types_pb2.Sampling, _Mapping]] = ..., output: _Optional[_Union[_types_pb2.OutputOptions, _Mapping]] = ..., deletion_rule: _Optional[str] = ...) -> None: ...

class AddRequest(_message.Message):
    __slots__ = ("mesh", "sketch", "sampling", "output")
    MESH_FIELD_NUMBER: _ClassVar[int]
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    SAMPLING_FIELD_NUMBER: _ClassVar[int]
    OUTPUT_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    sketch: _types_pb2.Sketch
    sampling: _types_pb2.Sampling
    output: _types_pb2.OutputOptions
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., sketch: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., sampling: _Optional[_Union[_types_pb2.Sampling, _Mapping]] = ..., output: _Optional[_Union[_types_pb2.OutputOptions, _Mapping]] = ...) -> None: ...

class DeleteRequest(_message.Message):
    __slots__ = ("mesh", "sketch", "output", "deletion_rule")
    MESH_FIELD_NUMBER: _ClassVar[int]
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    OUTPUT_FIELD_NUMBER: _ClassVar[int]
    DELETION_RULE_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    sketch: _types_pb2.Sketch
    output: _types_pb2.OutputOptions
    deletion_rule: str
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., sketch: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., output: _Optional[_Union[_types_pb2.OutputOptions, _Mapping]] = ..., deletion_rule: _Optional[str] = ...) -> None: ...

class RenderSketchRequest(_message.Message):
    __slots__ = ("mesh", "view")
    MESH_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    view: _types_pb2.View
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., view: _Optional[_Union[_types_pb2.View, _Mapping]] = ...) -> None: ...

class ImportRequest(_message.Message):
    __slots__ = ("data", "format", "view", "frame")
    DATA_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    FRAME_FIELD_NUMBER: _ClassVar[int]
    data: bytes
    format: str
    view: _types_pb2.View
    frame: _types_pb2.Frame
    def __init__(self, data: _Optional[bytes] = ..., format: _Optional[str] = ..., view: _Optional[_Union[_types_pb2.View, _Mapping]] = ..., frame: _Optional[_Union[_types_pb2.Frame, str]] = ...) -> None: ...

class ImportResponse(_message.Message):
    __slots__ = ("mesh", "sketch", "grid_faces")
    MESH_FIELD_NUMBER: _ClassVar[int]
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    GRID_FACES_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    sketch: _types_pb2.Sketch
    grid_faces: int
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., sketch: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., grid_faces: _Optional[int] = ...) -> None: ...

class SequenceStep(_message.Message):
    __slots__ = ("start", "view", "sampling", "output", "generate", "edit", "add", "delete", "deletion_rule")
    START_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    SAMPLING_FIELD_NUMBER: _ClassVar[int]
    OUTPUT_FIELD_NUMBER: _ClassVar[int]
    GENERATE_FIELD_NUMBER: _ClassVar[int]
    EDIT_FIELD_NUMBER: _ClassVar[int]
    ADD_FIELD_NUMBER: _ClassVar[int]
    DELETE_FIELD_NUMBER: _ClassVar[int]
    DELETION_RULE_FIELD_NUMBER: _ClassVar[int]
    start: _types_pb2.Mesh
    view: _types_pb2.View
    sampling: _types_pb2.Sampling
    output: _types_pb2.OutputOptions
    generate: _types_pb2.Sketch
    edit: EditSketches
    add: _types_pb2.Sketch
    delete: _types_pb2.Sketch
    deletion_rule: str
    def __init__(self, start: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., view: _Optional[_Union[_types_pb2.View, _Mapping]] = ..., sampling: _Optional[_Union[_types_pb2.Sampling, _Mapping]] = ..., output: _Optional[_Union[_types_pb2.OutputOptions, _Mapping]] = ..., generate: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., edit: _Optional[_Union[EditSketches, _Mapping]] = ..., add: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., delete: _Optional[_Union[_types_pb2.Sketch, _Mapping]] = ..., deletion_rule: _Optional[str] = ...) -> None: ...

class EditSketches(_message.Message):
    __slots__ = ("old_sketch", "new_sketch")
    OLD_SKETCH_FIELD_NUMBER: _ClassVar[int]
    NEW_SKETCH_FIELD_NUMBER: _ClassVar[int]
    old_sketch: bytes
    new_sketch: bytes
    def __init__(self, old_sketch: _Optional[bytes] = ..., new_sketch: _Optional[bytes] = ...) -> None: ...

class SequenceResult(_message.Message):
    __slots__ = ("index", "result")
    INDEX_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    index: int
    result: _types_pb2.EditResult
    def __init__(self, index: _Optional[int] = ..., result: _Optional[_Union[_types_pb2.EditResult, _Mapping]] = ...) -> None: ...

class EditEvent(_message.Message):
    __slots__ = ("faces", "progress", "result")
    FACES_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    faces: PartialFaces
    progress: GenerationProgress
    result: _types_pb2.EditResult
    def __init__(self, faces: _Optional[_Union[PartialFaces, _Mapping]] = ..., progress: _Optional[_Union[GenerationProgress, _Mapping]] = ..., result: _Optional[_Union[_types_pb2.EditResult, _Mapping]] = ...) -> None: ...

class PartialFaces(_message.Message):
    __slots__ = ("candidate", "reset", "positions", "candidate_faces")
    CANDIDATE_FIELD_NUMBER: _ClassVar[int]
    RESET_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    CANDIDATE_FACES_FIELD_NUMBER: _ClassVar[int]
    candidate: int
    reset: bool
    positions: _containers.RepeatedScalarFieldContainer[float]
    candidate_faces: int
    def __init__(self, candidate: _Optional[int] = ..., reset: _Optional[bool] = ..., positions: _Optional[_Iterable[float]] = ..., candidate_faces: _Optional[int] = ...) -> None: ...

class GenerationProgress(_message.Message):
    __slots__ = ("faces", "candidates")
    FACES_FIELD_NUMBER: _ClassVar[int]
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    faces: int
    candidates: int
    def __init__(self, faces: _Optional[int] = ..., candidates: _Optional[int] = ...) -> None: ...
