find_package(GTest REQUIRED)
include(GoogleTest)

add_library(radbake_test_support STATIC support/gltf_builder.cpp)
target_include_directories(radbake_test_support PUBLIC support)
target_link_libraries(radbake_test_support PUBLIC radbake_engine PRIVATE TinyGLTF::TinyGLTF)
target_compile_definitions(radbake_test_support PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(radbake_unit_tests
  unit/analytic_test.cpp
  unit/elements_test.cpp
  unit/loader_test.cpp
  unit/settings_test.cpp
  unit/cornell_test.cpp
  unit/gpu_test.cpp
  unit/gpu_solver_test.cpp
)
target_link_libraries(radbake_unit_tests PRIVATE radbake_test_support radbake_engine radbake_gpu GTest::gtest_main
  PkgConfig::OpenImageIO)
target_compile_definitions(radbake_unit_tests PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  RADBAKE_SERVER_BINARY="$<TARGET_FILE:radbake-server>" RADBAKE_ARTIFACT_DIR="${CMAKE_BINARY_DIR}/test-artifacts")
add_dependencies(radbake_unit_tests radbake-server)
gtest_discover_tests(radbake_unit_tests DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
target_compile_options(radbake_unit_tests PRIVATE -Wno-missing-field-initializers)
