# Shared by the engine, the service and the tests: files that appear whole or not at all, and
# the lightmaps' image formats.
add_library(radbake_common STATIC common/atomic_file.cpp common/image_io.cpp)
target_include_directories(radbake_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(radbake_common PRIVATE OpenEXR::OpenEXR PNG::PNG JPEG::JPEG)

# A .gltf and the files beside it packed into one GLB: the loader and the client both link it,
# the client without the engine.
add_library(radbake_gltf_pack STATIC common/gltf_pack.cpp)
target_include_directories(radbake_gltf_pack PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(radbake_gltf_pack PRIVATE nlohmann_json::nlohmann_json)

add_library(radbake_engine STATIC
  engine/atlas.cpp
  engine/chart_packing.cpp
  engine/uv_charts.cpp
  engine/bake.cpp
  engine/baker.cpp
  engine/checkpoint.cpp
  engine/elements.cpp
  engine/effect_plan.cpp
  engine/error_model.cpp
  engine/gpu_solver.cpp
  engine/outputs.cpp
  engine/ray_scene.cpp
  engine/reference_solver.cpp
  engine/scene_loader.cpp
  engine/seams.cpp
  engine/settings.cpp
  engine/solver.cpp
)

# The GPU side: a headless Vulkan context and one file per pass (shaders/<pass>.*.glsl).
add_library(radbake_gpu STATIC
  engine/gpu/context.cpp
  engine/gpu/descriptors.cpp
  engine/gpu/spirv_reflect.cpp
  engine/gpu/pass_sequence.cpp
  engine/gpu/patch_power.cpp
  engine/gpu/receivers.cpp
  engine/gpu/shot_apply.cpp
  engine/gpu/shot_scale.cpp
  engine/gpu/unshot_power.cpp
  engine/gpu/visibility.cpp
)
target_include_directories(radbake_gpu PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/engine/gpu)
target_link_libraries(radbake_gpu PUBLIC Vulkan::Vulkan PRIVATE radbake_shader_headers)
target_include_directories(radbake_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/engine)
target_link_libraries(radbake_engine
  PUBLIC nlohmann_json::nlohmann_json radbake_common radbake_gltf_pack
  # Private: the engine's callers (the service, the command, the benches) see bake_session.h,
  # never a GPU context, and compile without Vulkan.
  PRIVATE radbake_gpu radbake_shader_headers TinyGLTF::TinyGLTF Eigen3::Eigen meshoptimizer::meshoptimizer embree OpenMP::OpenMP_CXX Threads::Threads)

add_executable(radbake-server main.cpp)
target_link_libraries(radbake-server PRIVATE radbake_engine CLI11::CLI11)
# Where the page was built (empty without Node.js): the daemon's default --web-dir.
target_compile_definitions(radbake-server PRIVATE RADBAKE_WEB_DIR="${RADBAKE_WEB_DIR}")
if(TARGET radbake_web)
  add_dependencies(radbake-server radbake_web)
endif()

# The daemon: job service (queue, store, bakes), event fan-out, and the Beast HTTP/WebSocket server.
find_package(OpenSSL REQUIRED)
# The farm's queue and store (--queue): NATS JetStream through Debian's libnats-dev.
find_package(PkgConfig REQUIRED)
pkg_check_modules(NATS REQUIRED IMPORTED_TARGET libnats)
add_library(radbake_service STATIC
  service/auth.cpp
  service/event_hub.cpp
  service/farm.cpp
  service/http_server.cpp
  service/http_util.cpp
  service/job_queue.cpp
  service/job_service.cpp
  service/job_store.cpp
  service/metrics.cpp
  service/sha256.cpp
)
target_include_directories(radbake_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/service)
target_link_libraries(radbake_service PUBLIC radbake_engine radbake_proto Boost::boost Threads::Threads OpenSSL::SSL PRIVATE OpenSSL::Crypto PkgConfig::NATS)
target_link_libraries(radbake-server PRIVATE radbake_service)

# `cmake --install`: the daemon in bin/, its page in share/radbake/web (the deploy/ units and the
# container pass that as --web-dir; docs/farm.md).
include(GNUInstallDirs)
install(TARGETS radbake-server RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
if(RADBAKE_WEB_DIR)
  install(DIRECTORY ${RADBAKE_WEB_DIR}/ DESTINATION ${CMAKE_INSTALL_DATADIR}/radbake/web)
endif()
