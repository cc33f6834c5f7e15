# radbake: the thin client. It links the wire schema, Beast and OpenSSL (https), not the engine.
find_package(OpenSSL REQUIRED)
add_executable(radbake
  main.cpp
  commands.cpp
  watch.cpp
  http_client.cpp
  event_stream.cpp
  server_url.cpp
  retry.cpp
  tls.cpp
)
target_link_libraries(radbake PRIVATE radbake_proto radbake_gltf_pack CLI11::CLI11 Boost::boost Threads::Threads OpenSSL::SSL)
target_compile_definitions(radbake PRIVATE RADBAKE_VERSION="${PROJECT_VERSION}")
include(GNUInstallDirs)
install(TARGETS radbake RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
