add_library(radbake_engine STATIC
  engine/atlas.cpp
  engine/bake.cpp
  engine/elements.cpp
  engine/outputs.cpp
  engine/reference_solver.cpp
  engine/scene_loader.cpp
  engine/settings.cpp
)
target_include_directories(radbake_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/engine)
target_link_libraries(radbake_engine
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE TinyGLTF::TinyGLTF PkgConfig::OpenImageIO embree OpenMP::OpenMP_CXX Threads::Threads)

add_executable(radbake-server main.cpp)
target_link_libraries(radbake-server PRIVATE radbake_engine CLI11::CLI11)
