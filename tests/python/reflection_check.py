"""Lists a gRPC server's services through server reflection, as third-party clients do.

grpc.reflection.v1alpha through the official Python client (grpcio-reflection's descriptor
database, which resolves every service's file and its dependencies), and grpc.reflection.v1
with the same messages on the v1 path (the two versions' messages are the same on the wire).
Prints one JSON object: the services each version lists and, with --service, that service's
methods as resolved over v1alpha. Exit 3 when grpcio-reflection is not installed.

    python3 reflection_check.py --target 127.0.0.1:50050 --service meshpad.v1.Orchestrator
"""

import argparse
import json
import sys

try:
    import grpc
    from google.protobuf import descriptor_pool
    from grpc_reflection.v1alpha import reflection_pb2
    from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
        ProtoReflectionDescriptorDatabase,
    )
except ImportError as e:  # pragma: no cover - the test says what to install
    print(f"missing Python package: {e} (pip install -r tests/requirements.txt)", file=sys.stderr)
    sys.exit(3)


def v1_services(channel: grpc.Channel) -> list[str]:
    call = channel.stream_stream(
        "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
        request_serializer=reflection_pb2.ServerReflectionRequest.SerializeToString,
        response_deserializer=reflection_pb2.ServerReflectionResponse.FromString,
    )
    request = reflection_pb2.ServerReflectionRequest(list_services="")
    responses = list(call(iter([request]), timeout=10))
    if len(responses) != 1 or not responses[0].HasField("list_services_response"):
        raise SystemExit(f"unexpected v1 answer: {responses}")
    return sorted(s.name for s in responses[0].list_services_response.service)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--target", required=True, help="HOST:PORT")
    ap.add_argument("--service", help="a service whose methods to resolve")
    args = ap.parse_args()
    with grpc.insecure_channel(args.target) as channel:
        grpc.channel_ready_future(channel).result(timeout=10)
        db = ProtoReflectionDescriptorDatabase(channel)
        out = {
            "v1alpha_services": sorted(db.get_services()),
            "v1_services": v1_services(channel),
        }
        if args.service:
            pool = descriptor_pool.DescriptorPool(db)
            service = pool.FindServiceByName(args.service)
            out["methods"] = [
                {
                    "name": m.name,
                    "input": m.input_type.full_name,
                    "output": m.output_type.full_name,
                    "client_streaming": m.client_streaming,
                    "server_streaming": m.server_streaming,
                }
                for m in service.methods
            ]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
