# Benchmarks and studies: run by hand or by tests/bench/*.sh, never as timed tests.
add_executable(radbake_compare compare.cpp)
target_link_libraries(radbake_compare PRIVATE radbake_engine CLI11::CLI11)
add_executable(radbake_perf perf.cpp)
target_link_libraries(radbake_perf PRIVATE radbake_engine CLI11::CLI11)
add_executable(radbake_accuracy accuracy.cpp)
target_link_libraries(radbake_accuracy PRIVATE radbake_engine radbake_test_support CLI11::CLI11)
target_compile_options(radbake_accuracy PRIVATE -Wno-missing-field-initializers)
