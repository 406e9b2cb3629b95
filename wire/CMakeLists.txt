# Config files and the wire's config messages -> the core's structs.
add_library(mlin_config experiment_config.cc)
target_include_directories(mlin_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_config PUBLIC mlin_core mlin_proto absl::str_format)

# The wire contract in code (codec, validation, numerics identity), shared by
# the coordinator, the worker and the tools. Protobuf only, no gRPC.
add_library(mlin_wire codec.cc)
target_include_directories(mlin_wire PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_wire PUBLIC mlin_config mlin_proto)
target_compile_definitions(mlin_wire PRIVATE
  MLIN_ISA="${MLIN_ARCH}" MLIN_VERSION="${PROJECT_VERSION}")

if(MLIN_BUILD_TESTS)
  add_executable(experiment_config_test experiment_config_test.cc)
  target_link_libraries(experiment_config_test PRIVATE mlin_config GTest::gtest_main)
  gtest_discover_tests(experiment_config_test DISCOVERY_TIMEOUT 60)
endif()
