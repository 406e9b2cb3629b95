# The wire contract in code (codec, validation, numerics identity), shared by
# the coordinator, the worker and the tools. Protobuf only, no gRPC.
add_library(mlin_wire codec.cc)
target_include_directories(mlin_wire PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_wire PUBLIC mlin_config mlin_proto)
target_compile_definitions(mlin_wire PRIVATE
  MLIN_ISA="${MLIN_ARCH}" MLIN_VERSION="${PROJECT_VERSION}")
