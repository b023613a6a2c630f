from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SketchKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SKETCH_KIND_UNSPECIFIED: _ClassVar[SketchKind]
    SKETCH_KIND_DRAWING: _ClassVar[SketchKind]
    SKETCH_KIND_IMAGE: _ClassVar[SketchKind]

class Frame(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    FRAME_CLIENT: _ClassVar[Frame]
    FRAME_NORMALIZED: _ClassVar[Frame]

class CandidateSources(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CANDIDATE_SOURCES_UNSPECIFIED: _ClassVar[CandidateSources]
    CANDIDATE_SOURCES_BOTH: _ClassVar[CandidateSources]
    CANDIDATE_SOURCES_MODEL: _ClassVar[CandidateSources]
    CANDIDATE_SOURCES_LIBRARY: _ClassVar[CandidateSources]

class Source(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SOURCE_UNSPECIFIED: _ClassVar[Source]
    SOURCE_MODEL: _ClassVar[Source]
    SOURCE_LIBRARY: _ClassVar[Source]
    SOURCE_LIBRARY_EDIT: _ClassVar[Source]
SKETCH_KIND_UNSPECIFIED: SketchKind
SKETCH_KIND_DRAWING: SketchKind
SKETCH_KIND_IMAGE: SketchKind
FRAME_CLIENT: Frame
FRAME_NORMALIZED: Frame
CANDIDATE_SOURCES_UNSPECIFIED: CandidateSources
CANDIDATE_SOURCES_BOTH: CandidateSources
CANDIDATE_SOURCES_MODEL: CandidateSources
CANDIDATE_SOURCES_LIBRARY: CandidateSources
SOURCE_UNSPECIFIED: Source
SOURCE_MODEL: Source
SOURCE_LIBRARY: Source
SOURCE_LIBRARY_EDIT: Source

class View(_message.Message):
    __slots__ = ("azimuth_deg", "elevation_deg")
    AZIMUTH_DEG_FIELD_NUMBER: _ClassVar[int]
    ELEVATION_DEG_FIELD_NUMBER: _ClassVar[int]
    azimuth_deg: float
    elevation_deg: float
    def __init__(self, azimuth_deg: _Optional[float] = ..., elevation_deg: _Optional[float] = ...) -> None: ...

class Sketch(_message.Message):
    __slots__ = ("png", "view", "kind")
    PNG_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    png: bytes
    view: View
    kind: SketchKind
    def __init__(self, png: _Optional[bytes] = ..., view: _Optional[_Union[View, _Mapping]] = ..., kind: _Optional[_Union[SketchKind, str]] = ...) -> None: ...

class Mesh(_message.Message):
    __slots__ = ("positions", "indices")
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    INDICES_FIELD_NUMBER: _ClassVar[int]
    positions: _containers.RepeatedScalarFieldContainer[float]
    indices: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, positions: _Optional[_Iterable[float]] = ..., indices: _Optional[_Iterable[int]] = ...) -> None: ...

class Sampling(_message.Message):
    __slots__ = ("seed", "candidates", "max_faces", "sources")
    SEED_FIELD_NUMBER: _ClassVar[int]
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    MAX_FACES_FIELD_NUMBER: _ClassVar[int]
    SOURCES_FIELD_NUMBER: _ClassVar[int]
    seed: int
    candidates: int
    max_faces: int
    sources: CandidateSources
    def __init__(self, seed: _Optional[int] = ..., candidates: _Optional[int] = ..., max_faces: _Optional[int] = ..., sources: _Optional[_Union[CandidateSources, str]] = ...) -> None: ...

class LibraryItem(_message.Message):
    __slots__ = ("path", "sha256", "licence", "index", "scale", "offset", "yaw_deg", "fit_chamfer_1e3", "fit_silhouette_iou", "fit_score", "match_cd_1e3")
    PATH_FIELD_NUMBER: _ClassVar[int]
    SHA256_FIELD_NUMBER: _ClassVar[int]
    LICENCE_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    SCALE_FIELD_NUMBER: _ClassVar[int]
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    YAW_DEG_FIELD_NUMBER: _ClassVar[int]
    FIT_CHAMFER_1E3_FIELD_NUMBER: _ClassVar[int]
    FIT_SILHOUETTE_IOU_FIELD_NUMBER: _ClassVar[int]
    FIT_SCORE_FIELD_NUMBER: _ClassVar[int]
    MATCH_CD_1E3_FIELD_NUMBER: _ClassVar[int]
    path: str
    sha256: str
    licence: str
    index: int
    scale: _containers.RepeatedScalarFieldContainer[float]
    offset: _containers.RepeatedScalarFieldContainer[float]
    yaw_deg: float
    fit_chamfer_1e3: float
    fit_silhouette_iou: float
    fit_score: float
    match_cd_1e3: float
    def __init__(self, path: _Optional[str] = ..., sha256: _Optional[str] = ..., licence: _Optional[str] = ..., index: _Optional[int] = ..., scale: _Optional[_Iterable[float]] = ..., offset: _Optional[_Iterable[float]] = ..., yaw_deg: _Optional[float] = ..., fit_chamfer_1e3: _Optional[float] = ..., fit_silhouette_iou: _Optional[float] = ..., fit_score: _Optional[float] = ..., match_cd_1e3: _Optional[float] = ...) -> None: ...

class OutputOptions(_message.Message):
    __slots__ = ("frame", "glb")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    GLB_FIELD_NUMBER: _ClassVar[int]
    frame: Frame
    glb: bool
    def __init__(self, frame: _Optional[_Union[Frame, str]] = ..., glb: _Optional[bool] = ...) -> None: ...

class Stage(_message.Message):
    __slots__ = ("name", "ms")
    NAME_FIELD_NUMBER: _ClassVar[int]
    MS_FIELD_NUMBER: _ClassVar[int]
    name: str
    ms: float
    def __init__(self, name: _Optional[str] = ..., ms: _Optional[float] = ...) -> None: ...

class EditStats(_message.Message):
    __slots__ = ("faces_in", "faces_removed", "faces_added", "faces", "vertices", "erased_px", "added_px", "tokens", "candidates", "valid_candidates", "chosen", "first_face_ms", "sketch_cd_1e3")
    FACES_IN_FIELD_NUMBER: _ClassVar[int]
    FACES_REMOVED_FIELD_NUMBER: _ClassVar[int]
    FACES_ADDED_FIELD_NUMBER: _ClassVar[int]
    FACES_FIELD_NUMBER: _ClassVar[int]
    VERTICES_FIELD_NUMBER: _ClassVar[int]
    ERASED_PX_FIELD_NUMBER: _ClassVar[int]
    ADDED_PX_FIELD_NUMBER: _ClassVar[int]
    TOKENS_FIELD_NUMBER: _ClassVar[int]
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    VALID_CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    CHOSEN_FIELD_NUMBER: _ClassVar[int]
    FIRST_FACE_MS_FIELD_NUMBER: _ClassVar[int]
    SKETCH_CD_1E3_FIELD_NUMBER: _ClassVar[int]
    faces_in: int
    faces_removed: int
    faces_added: int
    faces: int
    vertices: int
    erased_px: int
    added_px: int
    tokens: int
    candidates: int
    valid_candidates: int
    chosen: int
    first_face_ms: float
    sketch_cd_1e3: float
    def __init__(self, faces_in: _Optional[int] = ..., faces_removed: _Optional[int] = ..., faces_added: _Optional[int] = ..., faces: _Optional[int] = ..., vertices: _Optional[int] = ..., erased_px: _Optional[int] = ..., added_px: _Optional[int] = ..., tokens: _Optional[int] = ..., candidates: _Optional[int] = ..., valid_candidates: _Optional[int] = ..., chosen: _Optional[int] = ..., first_face_ms: _Optional[float] = ..., sketch_cd_1e3: _Optional[float] = ...) -> None: ...

class EditResult(_message.Message):
    __slots__ = ("mesh", "glb", "removed_faces", "kept_faces", "vertex_map", "vertex_delete_prob", "sketch", "stats", "timings", "source", "library_item")
    MESH_FIELD_NUMBER: _ClassVar[int]
    GLB_FIELD_NUMBER: _ClassVar[int]
    REMOVED_FACES_FIELD_NUMBER: _ClassVar[int]
    KEPT_FACES_FIELD_NUMBER: _ClassVar[int]
    VERTEX_MAP_FIELD_NUMBER: _ClassVar[int]
    VERTEX_DELETE_PROB_FIELD_NUMBER: _ClassVar[int]
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    STATS_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    LIBRARY_ITEM_FIELD_NUMBER: _ClassVar[int]
    mesh: Mesh
    glb: bytes
    removed_faces: _containers.RepeatedScalarFieldContainer[int]
    kept_faces: int
    vertex_map: _containers.RepeatedScalarFieldContainer[int]
    vertex_delete_prob: _containers.RepeatedScalarFieldContainer[float]
    sketch: Sketch
    stats: EditStats
    timings: _containers.RepeatedCompositeFieldContainer[Stage]
    source: Source
    library_item: LibraryItem
    def __init__(self, mesh: _Optional[_Union[Mesh, _Mapping]] = ..., glb: _Optional[bytes] = ..., removed_faces: _Optional[_Iterable[int]] = ..., kept_faces: _Optional[int] = ..., vertex_map: _Optional[_Iterable[int]] = ..., vertex_delete_prob: _Optional[_Iterable[float]] = ..., sketch: _Optional[_Union[Sketch, _Mapping]] = ..., stats: _Optional[_Union[EditStats, _Mapping]] = ..., timings: _Optional[_Iterable[_Union[Stage, _Mapping]]] = ..., source: _Optional[_Union[Source, str]] = ..., library_item: _Optional[_Union[LibraryItem, _Mapping]] = ...) -> None: ...

class GridMesh(_message.Message):
    __slots__ = ("vertices", "indices")
    VERTICES_FIELD_NUMBER: _ClassVar[int]
    INDICES_FIELD_NUMBER: _ClassVar[int]
    vertices: bytes
    indices: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, vertices: _Optional[bytes] = ..., indices: _Optional[_Iterable[int]] = ...) -> None: ...

class StrokePlanes(_message.Message):
    __slots__ = ("width", "height", "keep", "edit")
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    KEEP_FIELD_NUMBER: _ClassVar[int]
    EDIT_FIELD_NUMBER: _ClassVar[int]
    width: int
    height: int
    keep: bytes
    edit: bytes
    def __init__(self, width: _Optional[int] = ..., height: _Optional[int] = ..., keep: _Optional[bytes] = ..., edit: _Optional[bytes] = ...) -> None: ...

class ModelInfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ModelInfo(_message.Message):
    __slots__ = ("model_type", "image_size", "layout", "max_seq_len", "weights")
    MODEL_TYPE_FIELD_NUMBER: _ClassVar[int]
    IMAGE_SIZE_FIELD_NUMBER: _ClassVar[int]
    LAYOUT_FIELD_NUMBER: _ClassVar[int]
    MAX_SEQ_LEN_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    model_type: str
    image_size: int
    layout: str
    max_seq_len: int
    weights: str
    def __init__(self, model_type: _Optional[str] = ..., image_size: _Optional[int] = ..., layout: _Optional[str] = ..., max_seq_len: _Optional[int] = ..., weights: _Optional[str] = ...) -> None: ...
