#!/usr/bin/env bash
# Generates the Python modules of proto/meshpad/v1 into meshpad_client/_gen (committed), or
# into the folder given as the one argument (the tests compare the two).
#
# protoc names the modules after the proto paths (`from meshpad.v1 import types_pb2`); the
# imports between them are rewritten to relative ones so the code lives inside the
# meshpad_client package without a top-level `meshpad` on sys.path, while the descriptors
# keep their canonical file names (meshpad/v1/*.proto), as server reflection reports them.
#
# Works from any directory. PYTHON picks the interpreter that has grpcio-tools (default
# python3; the pinned version of requirements.txt, whose runtime versions the code names).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
proto_root="$(cd "$here/../../proto" && pwd)"
python="${PYTHON:-python3}"
pkg="$here/meshpad_client"
out="${1:-$pkg/_gen}"

# Generated into a scratch folder and moved into place, so a failed run leaves the old code.
tmp="$(mktemp -d "$(dirname "$out")/._gen.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

"$python" -m grpc_tools.protoc -I "$proto_root" \
    --python_out="$tmp" --grpc_python_out="$tmp" --pyi_out="$tmp" \
    "$proto_root"/meshpad/v1/*.proto

for f in "$tmp"/meshpad/v1/*.py "$tmp"/meshpad/v1/*.pyi; do
    sed -E 's/^from meshpad\.v1 import /from . import /' "$f" >"$f.new"
    mv "$f.new" "$f"
done
# The package is a client: protoc's server half (the Servicer base classes, whose methods only
# raise NotImplementedError, and add_*Servicer_to_server) is dropped, so nothing in it is a stub.
"$python" - "$tmp"/meshpad/v1/*_pb2_grpc.py <<'PY'
import re, sys
server = re.compile(r"(class \w+Servicer\b|def add_\w+Servicer_to_server\b)")
for path in sys.argv[1:]:
    kept, skip = [], False
    for line in open(path).read().splitlines(keepends=True):
        if line.strip() and not line[0].isspace():
            skip = bool(server.match(line))
        if not skip:
            kept.append(line)
    open(path, "w").write("".join(kept))
PY
touch "$tmp/__init__.py" "$tmp/meshpad/__init__.py" "$tmp/meshpad/v1/__init__.py"

rm -rf "$out"
mv "$tmp" "$out"
trap - EXIT
echo "generated $(ls "$out"/meshpad/v1/*_pb2*.py | wc -l | tr -d ' ') modules in $out"
