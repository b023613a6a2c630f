from . import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class DeletionRequest(_message.Message):
    __slots__ = ("mesh", "strokes", "view", "rule")
    MESH_FIELD_NUMBER: _ClassVar[int]
    STROKES_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    RULE_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.GridMesh
    strokes: _types_pb2.StrokePlanes
    view: _types_pb2.View
    rule: str
    def __init__(self, mesh: _Optional[_Union[_types_pb2.GridMesh, _Mapping]] = ..., strokes: _Optional[_Union[_types_pb2.StrokePlanes, _Mapping]] = ..., view: _Optional[_Union[_types_pb2.View, _Mapping]] = ..., rule: _Optional[str] = ...) -> None: ...

class DeletionResponse(_message.Message):
    __slots__ = ("kept", "removed_faces", "vertex_prob", "vertex_deleted", "vertex_hidden")
    KEPT_FIELD_NUMBER: _ClassVar[int]
    REMOVED_FACES_FIELD_NUMBER: _ClassVar[int]
    VERTEX_PROB_FIELD_NUMBER: _ClassVar[int]
    VERTEX_DELETED_FIELD_NUMBER: _ClassVar[int]
    VERTEX_HIDDEN_FIELD_NUMBER: _ClassVar[int]
    kept: _types_pb2.GridMesh
    removed_faces: _containers.RepeatedScalarFieldContainer[int]
    vertex_prob: _containers.RepeatedScalarFieldContainer[float]
    vertex_deleted: _containers.RepeatedScalarFieldContainer[bool]
    vertex_hidden: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, kept: _Optional[_Union[_types_pb2.GridMesh, _Mapping]] = ..., removed_faces: _Optional[_Iterable[int]] = ..., vertex_prob: _Optional[_Iterable[float]] = ..., vertex_deleted: _Optional[_Iterable[bool]] = ..., vertex_hidden: _Optional[_Iterable[bool]] = ...) -> None: ...
