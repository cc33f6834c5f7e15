# The wire schema, compiled once into a library both the daemon and the client link.
add_library(radbake_proto STATIC radbake.proto wire.cpp)
protobuf_generate(TARGET radbake_proto LANGUAGE cpp)
target_include_directories(radbake_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(radbake_proto PUBLIC protobuf::libprotobuf)
# Generated code is not ours to warn about.
set_source_files_properties(${CMAKE_CURRENT_BINARY_DIR}/radbake.pb.cc PROPERTIES COMPILE_OPTIONS -w)
