# The science, by concept, in one library (no gRPC, no protobuf: it would
# cost every includer seconds of compile, and the core must not depend on the
# wire). Each folder includes only the folders before it in this list:
#   math/       the deterministic arithmetic: per-ISA kernels, the random
#               engine, the floating-point environment, hashes
#   env/        the environments and their registry
#   nn/         the genome's layout and the networks that read it
#   learning/   normaliser, PPO, the lifetime, adaptation
#   evolution/  the GA, lineages, the numerics fingerprint
#   checks/     what a worker's answer must satisfy (its own library)
#   cli/        command-line parsing shared by the binaries
#   testing/    test support (header only; a test of any folder may use it)
add_library(mlin_core
  math/rng.cc
  math/sha256.cc
  math/fp_env.cc
  math/kernels.cc
  math/kernels_portable.cc
  env/nav_env.cc
  env/point_goal_env.cc
  env/env.cc
  nn/genome.cc
  nn/mlp.cc
  learning/normalizer.cc
  learning/ppo.cc
  learning/lifetime.cc
  learning/adaptation.cc
  evolution/ga.cc
  evolution/lineage.cc
  evolution/numerics.cc
)
# Safety Gym's Point-Goal on MuJoCo (SPEC §7). MuJoCo's physics calls glibc's
# libm, so its bits depend on the CPU family and the C library; a build
# without it (the core-only aarch64 cross build) has the other environments.
option(MLIN_WITH_MUJOCO "Build the MuJoCo environment safety_point_goal" ON)
if(MLIN_WITH_MUJOCO)
  # Debian's mujocoConfig.cmake names qhull's headers (libqhull-dev), which
  # the C API does not need: find the header and the library directly.
  find_path(MUJOCO_INCLUDE_DIR mujoco/mujoco.h)
  find_library(MUJOCO_LIBRARY NAMES mujoco)
  if(NOT MUJOCO_INCLUDE_DIR OR NOT MUJOCO_LIBRARY)
    message(FATAL_ERROR "MuJoCo not found: install libmujoco-dev "
      "(scripts/install_deps.sh) or configure with -DMLIN_WITH_MUJOCO=OFF")
  endif()
  target_sources(mlin_core PRIVATE env/safety_point_goal_env.cc)
  target_include_directories(mlin_core SYSTEM PUBLIC ${MUJOCO_INCLUDE_DIR})
  target_link_libraries(mlin_core PUBLIC ${MUJOCO_LIBRARY})
  target_compile_definitions(mlin_core PUBLIC MLIN_WITH_MUJOCO=1)
endif()
# The kernels, one file per ISA, each compiled for exactly its level and
# chosen at run time (common/math/kernels.cc). The portable file gets the
# x86-64 baseline so it runs on any x86-64 CPU whatever MLIN_ARCH says.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_sources(mlin_core PRIVATE math/kernels_avx2.cc math/kernels_avx512.cc)
  set_source_files_properties(math/kernels_avx512.cc PROPERTIES COMPILE_OPTIONS
    "-march=x86-64-v4;-fno-math-errno")
  set_source_files_properties(math/kernels_avx2.cc PROPERTIES COMPILE_OPTIONS
    "-march=x86-64-v3;-fno-math-errno")
  set_source_files_properties(math/kernels_portable.cc PROPERTIES COMPILE_OPTIONS
    "-march=x86-64;-fno-math-errno")
endif()
target_include_directories(mlin_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_core PUBLIC
  Eigen3::Eigen glog::glog
  absl::status absl::statusor absl::strings absl::span
  absl::synchronization
  PRIVATE OpenSSL::Crypto)

# The checks a worker's answer must pass before it is believed: used by the
# coordinator's dispatcher and by tests, not by a worker.
add_library(mlin_result_checks checks/result_checks.cc)
target_link_libraries(mlin_result_checks PUBLIC mlin_core)

if(MLIN_BUILD_TESTS)
  set(MLIN_CORE_TESTS
    math/fnv math/rng math/kernels math/sha256
    env/nav_env env/point_goal_env env/env
    nn/genome nn/mlp
    learning/normalizer learning/ppo learning/lifetime learning/adaptation
    evolution/ga evolution/lineage evolution/numerics
    checks/result_checks)
  if(MLIN_WITH_MUJOCO)
    list(APPEND MLIN_CORE_TESTS env/safety_point_goal_env)
  endif()
  foreach(path ${MLIN_CORE_TESTS})
    get_filename_component(t ${path} NAME)
    add_executable(${t}_test ${path}_test.cc)
    target_link_libraries(${t}_test PRIVATE mlin_core mlin_result_checks
      GTest::gtest_main)
    gtest_discover_tests(${t}_test DISCOVERY_TIMEOUT 60)
  endforeach()
endif()

# Command-line parsing shared by the binaries (--help exits 0).
add_library(mlin_cli cli/cli.cc)
target_include_directories(mlin_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_cli PUBLIC mlin_core absl::flags absl::flags_parse
  absl::flags_usage)

# A server's start (glog to stderr, the deadlock detector off): the service
# binaries only, as the core-only cross build has no glog flags.
if(MLIN_BUILD_SERVICE)
  add_library(mlin_server_init cli/server_init.cc)
  target_link_libraries(mlin_server_init PUBLIC mlin_cli glog::glog
    absl::synchronization)
endif()
