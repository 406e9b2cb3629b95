# The evaluator contract (EvalJob, PopulationEvaluator) and the local-threads
# evaluator: no gRPC, so the GA loop and its tests need none.
add_library(mlin_population_evaluator population_evaluator.cc)
target_include_directories(mlin_population_evaluator PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_population_evaluator PUBLIC mlin_core mlin_proto
  absl::synchronization)

# The dispatcher's parts, each with one job (RemoteEvaluator wires them):
# the workers (pool), the wire (transport), which jobs go where (scheduler,
# call_sizing), which answers stand (verifier), and how runs that share the
# fleet share its slots (slot_broker).
add_library(mlin_dispatch run_config.cc pool.cc transport.cc scheduler.cc
  call_sizing.cc verifier.cc slot_broker.cc)
target_include_directories(mlin_dispatch PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_dispatch PUBLIC mlin_population_evaluator mlin_rpc
  mlin_wire mlin_config mlin_result_checks mlin_proto absl::flat_hash_map
  absl::flat_hash_set absl::inlined_vector absl::strings absl::str_format)

if(MLIN_BUILD_TESTS)
  # call_sizing_test keeps its name: it needs no gRPC.
  add_executable(call_sizing_test call_sizing_test.cc call_sizing.cc)
  target_include_directories(call_sizing_test PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(call_sizing_test PRIVATE GTest::gtest_main)
  gtest_discover_tests(call_sizing_test DISCOVERY_TIMEOUT 60)
  foreach(part pool scheduler verifier transport slot_broker)
    add_executable(dispatch_${part}_test ${part}_test.cc)
    target_link_libraries(dispatch_${part}_test PRIVATE mlin_dispatch
      GTest::gtest_main)
    gtest_discover_tests(dispatch_${part}_test DISCOVERY_TIMEOUT 60)
  endforeach()
endif()
