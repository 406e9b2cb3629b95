# The Python client's gRPC stubs, generated into python/mlin/v1/ from proto/
# (python/generate_stubs.sh, which runs python/mlin/stubs.py; git ignores
# them), and its tests.
find_program(MLIN_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(MLIN_GRPC_PYTHON_PLUGIN)
  file(GLOB MLIN_PROTOS ${PROJECT_SOURCE_DIR}/proto/mlin/v1/*.proto)
  add_custom_command(
    OUTPUT ${CMAKE_CURRENT_SOURCE_DIR}/mlin/v1/service_pb2_grpc.py
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/generate_stubs.sh
    DEPENDS ${MLIN_PROTOS} ${CMAKE_CURRENT_SOURCE_DIR}/generate_stubs.sh
      ${CMAKE_CURRENT_SOURCE_DIR}/mlin/stubs.py
    COMMENT "Python stubs for python/mlin")
  add_custom_target(python_stubs ALL
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mlin/v1/service_pb2_grpc.py)
  if(MLIN_BUILD_TESTS)
    add_test(NAME python_client
      COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider
        ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    set_tests_properties(python_client PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE
      ENVIRONMENT "MLIN_BUILD_DIR=${CMAKE_BINARY_DIR};PYTHONDONTWRITEBYTECODE=1")
  endif()
else()
  message(STATUS "grpc_python_plugin not found: no Python stubs "
    "(apt-get install protobuf-compiler-grpc)")
endif()
