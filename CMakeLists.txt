cmake_minimum_required(VERSION 3.20)
project(mlin VERSION 0.1.0 LANGUAGES CXX)

# mlin: Meta-Learned Instinctual Networks (Grbic & Risi, ALIFE 2020) as a
# distributed evolution service. common/ is the science (no gRPC); the
# service layers (proto/, worker/, coordinator/) sit on top of it.

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# -march for everything but the kernels. The numerics do not depend on it:
# the float kernels are compiled per ISA (AVX-512, AVX2 + FMA, portable) and
# chosen at run time, all with the same bits (common/math/kernels.h), and the rest
# is scalar IEEE code with contraction off. So the default is a portable
# level, the image and a native build are one set of numbers, and "native"
# stays an option.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  set(MLIN_ARCH_DEFAULT "x86-64-v2")
else()
  set(MLIN_ARCH_DEFAULT "")
endif()
set(MLIN_ARCH "${MLIN_ARCH_DEFAULT}" CACHE STRING
  "-march level for the code outside the kernels (e.g. native)")
option(MLIN_BUILD_SERVICE "Build the gRPC service (worker, coordinator, mlinctl)" ON)
option(MLIN_BUILD_BENCH "Build Google Benchmark targets" ON)
option(MLIN_BUILD_TESTS "Build the tests" ON)
option(MLIN_BUILD_FUZZERS "Build the libFuzzer targets (clang)" OFF)
if(MLIN_BUILD_FUZZERS)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# Flags that would change fitness bits behind the code's back: unsafe
# reassociation, reciprocal approximations, flush-to-zero at start-up. The
# results must not depend on them, so the build refuses them.
foreach(flags_var CMAKE_CXX_FLAGS CMAKE_CXX_FLAGS_RELEASE CMAKE_CXX_FLAGS_DEBUG
        CMAKE_CXX_FLAGS_RELWITHDEBINFO CMAKE_CXX_FLAGS_MINSIZEREL MLIN_ARCH)
  foreach(bad -ffast-math -Ofast -mrecip -ffp-contract=fast -ffp-contract=on
          -funsafe-math-optimizations
          -fassociative-math -freciprocal-math -ffinite-math-only)
    string(FIND " ${${flags_var}} " "${bad}" at)
    if(NOT at EQUAL -1)
      message(FATAL_ERROR "${flags_var} contains ${bad}: mlin's results must "
        "be the same bits on every machine, and ${bad} changes them")
    endif()
  endforeach()
endforeach()

option(MLIN_WERROR "Treat warnings as errors (CI builds with it)" OFF)
add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # GCC 12 warns inside its own AVX-512 intrinsic headers (the `__Y` of
  # _mm512_undefined_*) wherever Eigen inlines them: GCC bug 105593, a false
  # positive in system headers that no code of ours can fix.
  add_compile_options(-Wno-maybe-uninitialized)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  # The lock annotations (ABSL_GUARDED_BY, ABSL_EXCLUSIVE_LOCKS_REQUIRED) are
  # checked by the compiler on every clang build, and a violation fails it.
  add_compile_options(-Wthread-safety -Werror=thread-safety)
endif()
if(MLIN_WERROR)
  add_compile_options(-Werror)
endif()
if(MLIN_ARCH)
  add_compile_options(-march=${MLIN_ARCH})
endif()
# No FMA contraction anywhere: the compiler must not fuse a*b + c on one
# target and not on another (it would change bits between builds). Kernels
# that want FMA say so explicitly (intrinsics or std::fma).
add_compile_options(-ffp-contract=off)
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(absl CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
# SHA-256 for lineage keys (gRPC links the same libcrypto).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
option(MLIN_GLOG_SHIM "Core only: a minimal CHECK/LOG header instead of glog (cross builds, scripts/numerics_aarch64.sh)" OFF)
if(MLIN_GLOG_SHIM)
  if(MLIN_BUILD_SERVICE OR MLIN_BUILD_TESTS OR MLIN_BUILD_BENCH)
    message(FATAL_ERROR "MLIN_GLOG_SHIM is for core-only builds: set MLIN_BUILD_SERVICE, MLIN_BUILD_TESTS and MLIN_BUILD_BENCH to OFF")
  endif()
  add_library(mlin_glog_shim INTERFACE)
  target_include_directories(mlin_glog_shim INTERFACE ${PROJECT_SOURCE_DIR}/cmake/glog_shim)
  add_library(glog::glog ALIAS mlin_glog_shim)
else()
  find_package(glog REQUIRED)
endif()
if(MLIN_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  include(GoogleTest)
endif()

if(MLIN_BUILD_SERVICE)
  find_package(Protobuf REQUIRED)
  find_package(gRPC CONFIG REQUIRED)
  add_subdirectory(proto)
endif()
add_subdirectory(common)
if(MLIN_BUILD_SERVICE)
  add_subdirectory(wire)
  add_subdirectory(http)
  add_subdirectory(worker)
  add_subdirectory(coordinator)
  add_subdirectory(python)
  if(MLIN_BUILD_TESTS)
    add_subdirectory(tests)
  endif()
  add_subdirectory(tests/fuzz)
endif()
add_subdirectory(analysis)
add_subdirectory(tools)
if(MLIN_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
