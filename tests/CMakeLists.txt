# Tests that cross processes: real coordinators, workers and mlinctl on
# 127.0.0.1, by concern in tests/integration/*_test.py around one cluster
# fixture (tests/integration/cluster.py). One ctest entry per test method,
# read from the files themselves: integration.<name> for `def test_<name>`
# (http.<name> for http_test.py), so registration follows the files.
file(GLOB MLIN_INTEGRATION_FILES ${CMAKE_CURRENT_SOURCE_DIR}/integration/*_test.py)
foreach(f ${MLIN_INTEGRATION_FILES})
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${f})
  get_filename_component(stem ${f} NAME_WE)
  set(prefix integration)
  if(stem STREQUAL "http_test")
    set(prefix http)
  endif()
  file(STRINGS ${f} class_lines REGEX "^class [A-Za-z0-9_]+\\(")
  list(LENGTH class_lines n_classes)
  if(NOT n_classes EQUAL 1)
    message(FATAL_ERROR "${f}: one test class expected, found ${n_classes}")
  endif()
  string(REGEX REPLACE "^class ([A-Za-z0-9_]+)\\(.*" "\\1" class "${class_lines}")
  file(STRINGS ${f} test_lines REGEX "^    def test_[A-Za-z0-9_]+\\(")
  foreach(line ${test_lines})
    string(REGEX REPLACE "^    def test_([A-Za-z0-9_]+)\\(.*" "\\1" c "${line}")
    add_test(NAME ${prefix}.${c}
      COMMAND /usr/bin/python3 ${f} --build_dir=${CMAKE_BINARY_DIR} ${class}.test_${c})
    # TIMEOUT: a hang guard far above any run's need (a loaded machine
    # may be several times slower than a quiet one).
    set_tests_properties(${prefix}.${c} PROPERTIES TIMEOUT 900 RUN_SERIAL TRUE
      SKIP_RETURN_CODE 77)
  endforeach()
endforeach()

# deploy/k8s structural checks (no cluster needed).
add_test(NAME k8s_manifests
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/k8s_manifest_test.py
    --build_dir=${CMAKE_BINARY_DIR})

# 32 worker processes + a coordinator on loopback (tests/load_test.py).
add_test(NAME load_32_workers
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/load_test.py
    --build_dir=${CMAKE_BINARY_DIR})
set_tests_properties(load_32_workers PROPERTIES TIMEOUT 400 RUN_SERIAL TRUE)

add_executable(rpc_robustness_test rpc_robustness_test.cc)
target_link_libraries(rpc_robustness_test PRIVATE mlin_worker_rpc mlin_coordinator_rpc
  GTest::gtest_main)
gtest_discover_tests(rpc_robustness_test DISCOVERY_TIMEOUT 60)

add_executable(remote_evaluator_test remote_evaluator_test.cc)
target_link_libraries(remote_evaluator_test PRIVATE mlin_coordinator_rpc GTest::gtest_main)
gtest_discover_tests(remote_evaluator_test DISCOVERY_TIMEOUT 60)
add_executable(remote_evaluator_streams_test remote_evaluator_streams_test.cc)
target_link_libraries(remote_evaluator_streams_test PRIVATE mlin_coordinator_rpc
  mlin_worker_rpc GTest::gtest_main)
gtest_discover_tests(remote_evaluator_streams_test DISCOVERY_TIMEOUT 60)

# The golden runs (tests/golden/) replay bit for bit on every machine and
# kernel path (numerics version 2).
add_test(NAME golden_runs
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/golden_runs_test.py
    --build_dir=${CMAKE_BINARY_DIR})
set_tests_properties(golden_runs PROPERTIES TIMEOUT 400 RUN_SERIAL TRUE)

# The report's interval estimates (analysis/stats.py: IQM, stratified bootstrap).
add_test(NAME report_stats
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/stats_test.py)

# Every "SPEC §n" in the tree resolves to a section of docs/SPEC.md.
add_test(NAME spec_references
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/spec_refs_test.py
    --root=${PROJECT_SOURCE_DIR})

# Every repository path that a script, doc or build file names exists.
add_test(NAME repo_paths
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/repo_paths_test.py
    --root=${PROJECT_SOURCE_DIR})

# The include graph between folders has no cycle and the core no protobuf.
add_test(NAME include_layers
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/include_layers_test.py
    --root=${PROJECT_SOURCE_DIR})

add_executable(coordinator_service_test coordinator_service_test.cc)
target_link_libraries(coordinator_service_test PRIVATE mlin_coordinator_rpc
  GTest::gtest_main)
gtest_discover_tests(coordinator_service_test DISCOVERY_TIMEOUT 60)

if(MLIN_WITH_MUJOCO)
  # SafetyPointGoal's observation, reward and cost recomputed in Python from
  # the states tools/safety_states dumps.
  add_test(NAME safety_reference
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/safety_reference.py
      --build_dir=${CMAKE_BINARY_DIR})
  set_tests_properties(safety_reference PROPERTIES TIMEOUT 400)
endif()
