# HTTP for the read-only endpoints (/metrics, the dashboard, its JSON API):
# cpp-httplib 0.11, Debian's compiled library, with its pkg-config flags
# (its feature macros must match how the library was built).
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

# The dashboard page, compiled in (re-generated when the page changes).
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/dashboard.html)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/dashboard.html MLIN_DASHBOARD_HTML)
string(FIND "${MLIN_DASHBOARD_HTML}" ")mlin_dashboard" MLIN_DASHBOARD_BAD)
if(NOT MLIN_DASHBOARD_BAD EQUAL -1)
  message(FATAL_ERROR "http/dashboard.html must not contain ')mlin_dashboard'")
endif()
configure_file(dashboard.cc.in ${CMAKE_CURRENT_BINARY_DIR}/dashboard.cc @ONLY)

add_library(mlin_http http_server.cc prometheus.cc
  ${CMAKE_CURRENT_BINARY_DIR}/dashboard.cc)
target_include_directories(mlin_http PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mlin_http PUBLIC absl::status absl::statusor absl::strings
  absl::str_format PRIVATE PkgConfig::HTTPLIB glog::glog)

if(MLIN_BUILD_TESTS)
  add_executable(http_test http_test.cc)
  target_link_libraries(http_test PRIVATE mlin_http PkgConfig::HTTPLIB GTest::gtest_main)
  gtest_discover_tests(http_test DISCOVERY_TIMEOUT 60)
endif()
