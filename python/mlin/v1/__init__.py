"""The mlin.v1 protobuf and gRPC stubs, generated from proto/mlin/v1/ by
python/generate_stubs.sh (or the CMake build) next to this file."""
