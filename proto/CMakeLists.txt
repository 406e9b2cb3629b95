# Messages only (protobuf, no gRPC): the config and checkpoint code links this.
add_library(mlin_proto
  mlin/v1/config.proto mlin/v1/service.proto mlin/v1/checkpoint.proto)
target_link_libraries(mlin_proto PUBLIC protobuf::libprotobuf)
target_include_directories(mlin_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET mlin_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})

# The gRPC stubs, for the service layers only.
add_library(mlin_grpc mlin/v1/service.proto)
target_link_libraries(mlin_grpc PUBLIC mlin_proto gRPC::grpc++)
target_include_directories(mlin_grpc PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET mlin_grpc LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})

# gRPC helpers (status mapping, server start-up, channels, signals).
find_package(OpenSSL REQUIRED)  # comes with libgrpc++-dev (libssl-dev)
add_library(mlin_rpc grpc_util.cc)
target_link_libraries(mlin_rpc PUBLIC mlin_grpc gRPC::grpc++_reflection
  absl::status absl::statusor absl::strings absl::flags mlin_cli absl::synchronization
  PRIVATE OpenSSL::Crypto)
target_include_directories(mlin_rpc PUBLIC ${PROJECT_SOURCE_DIR})

# Health-check client stubs (mlinctl health, the containers' HEALTHCHECK).
add_library(mlin_health_client grpc/health/v1/health.proto)
target_link_libraries(mlin_health_client PUBLIC gRPC::grpc++)
target_include_directories(mlin_health_client PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET mlin_health_client LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})
protobuf_generate(TARGET mlin_health_client LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})
