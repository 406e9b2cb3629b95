add_library(mlin_worker_lib evaluation_service.cc)
target_link_libraries(mlin_worker_lib PUBLIC mlin_wire)

add_library(mlin_worker_rpc worker_service.cc)
target_link_libraries(mlin_worker_rpc PUBLIC mlin_worker_lib mlin_rpc mlin_http)

add_executable(mlin_worker mlin_worker.cc)
target_link_libraries(mlin_worker PRIVATE mlin_worker_rpc mlin_server_init
  absl::flags absl::flags_parse)

if(MLIN_BUILD_TESTS)
  add_executable(evaluation_service_test evaluation_service_test.cc)
  target_link_libraries(evaluation_service_test PRIVATE mlin_worker_lib GTest::gtest_main)
  gtest_discover_tests(evaluation_service_test DISCOVERY_TIMEOUT 60)
endif()
