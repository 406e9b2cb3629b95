#!/usr/bin/env bash
# Generates the mlin.v1 protobuf and gRPC stubs of proto/ into
# python/mlin/v1/ (protoc 3.21 and grpc_python_plugin, from Debian's
# protobuf-compiler and protobuf-compiler-grpc; Debian's python3-grpc-tools
# is too old for proto3 `optional`). The CMake build runs it too.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
plugin=$(command -v grpc_python_plugin || true)
if [ -z "$plugin" ]; then
  echo "generate_stubs: grpc_python_plugin not found (apt-get install protobuf-compiler-grpc)" >&2
  exit 1
fi
protoc --python_out="$here" --grpc_out="$here" --plugin=protoc-gen-grpc="$plugin" \
  -I "$root/proto" "$root"/proto/mlin/v1/*.proto
echo "generate_stubs: wrote $(ls "$here"/mlin/v1/*_pb2*.py | wc -l) modules to $here/mlin/v1/"
