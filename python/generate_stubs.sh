#!/usr/bin/env bash
# Generates the mlin.v1 protobuf and gRPC stubs of proto/ into
# python/mlin/v1/ (the CMake build runs it too). The generator itself is
# python/mlin/stubs.py, which the tests use as well; arguments pass on
# (--out=DIR writes DIR/mlin/v1/ instead).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
exec /usr/bin/python3 "$here/mlin/stubs.py" "$@"
