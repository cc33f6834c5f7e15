# radbake: the thin client. It links the wire schema and Beast, not the engine.
add_executable(radbake main.cpp)
target_link_libraries(radbake PRIVATE radbake_proto CLI11::CLI11 Boost::boost Threads::Threads)
