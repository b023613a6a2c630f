"""The generated protobuf and gRPC modules of ``proto/meshpad/v1``.

They are committed under ``_gen`` (made by ``generate.sh``, checked against the protos by the
repository's tests), so installing the package needs no protobuf compiler.
"""

from ._gen.meshpad.v1 import orchestrator_pb2 as pb
from ._gen.meshpad.v1 import orchestrator_pb2_grpc as pb_grpc
from ._gen.meshpad.v1 import types_pb2

__all__ = ["pb", "pb_grpc", "types_pb2"]
