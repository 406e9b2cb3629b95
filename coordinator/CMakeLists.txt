# How a population is evaluated (coordinator/dispatch/): the evaluator
# contract and local threads (no gRPC), and remote workers in parts.
add_subdirectory(dispatch)

# The coordinator's logic without gRPC (run store, GA loop).
add_library(mlin_coordinator_lib run_store.cc evolution.cc ancestry.cc
  crash_points.cc tensorboard.cc)
target_include_directories(mlin_coordinator_lib PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_coordinator_lib PUBLIC mlin_population_evaluator
  mlin_config mlin_result_checks mlin_proto absl::strings absl::str_format)

# The gRPC parts: remote dispatch and the progress service.
add_library(mlin_coordinator_rpc remote_evaluator.cc coordinator_service.cc
  run_setup.cc run_manager.cc
  http_endpoints.cc)
target_link_libraries(mlin_coordinator_rpc PUBLIC mlin_coordinator_lib mlin_dispatch mlin_rpc
  mlin_wire mlin_http absl::flat_hash_map absl::flat_hash_set
  absl::inlined_vector)

add_executable(mlin_coordinator mlin_coordinator.cc)
target_link_libraries(mlin_coordinator PRIVATE mlin_coordinator_rpc mlin_server_init
  absl::flags absl::flags_parse absl::cleanup)

if(MLIN_BUILD_TESTS)
  add_executable(run_store_test run_store_test.cc)
  target_link_libraries(run_store_test PRIVATE mlin_coordinator_lib GTest::gtest_main)
  gtest_discover_tests(run_store_test DISCOVERY_TIMEOUT 60)
  add_executable(evolution_test evolution_test.cc)
  target_link_libraries(evolution_test PRIVATE mlin_coordinator_lib GTest::gtest_main)
  gtest_discover_tests(evolution_test DISCOVERY_TIMEOUT 60)
  add_executable(tensorboard_test tensorboard_test.cc)
  target_link_libraries(tensorboard_test PRIVATE mlin_coordinator_lib GTest::gtest_main)
  gtest_discover_tests(tensorboard_test DISCOVERY_TIMEOUT 60)
endif()
