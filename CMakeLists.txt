cmake_minimum_required(VERSION 3.25)
project(radbake VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(RADBAKE_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(RADBAKE_BUILD_TESTS "Build the tests" ON)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
# The version, declared once (project() above): report.json, scene.glb's generator, the Server
# header and radbake_build_info all read it.
add_compile_definitions(RADBAKE_VERSION="${PROJECT_VERSION}")
if(RADBAKE_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(OpenMP REQUIRED)
find_package(TinyGLTF REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
# The lightmaps' files: OpenEXR and libpng (server/common/image_io.h says why not OpenImageIO).
find_package(OpenEXR 3 REQUIRED)
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(embree 3 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(meshoptimizer REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Vulkan REQUIRED)
find_package(Protobuf REQUIRED)
find_package(Boost 1.74 REQUIRED)

# The web page (web/, docs/web.md): its npm packages installed from web/package-lock.json and
# bundled with esbuild at build time. Without Node.js and npm the C++ builds as before and the
# daemon serves no page (it says so at / and on start-up).
option(RADBAKE_WEB "Build the web page (needs Node.js and npm)" ON)
set(RADBAKE_WEB_DIR "")
if(RADBAKE_WEB)
  find_program(NODE_EXECUTABLE node)
  find_program(NPM_EXECUTABLE npm)
  if(NODE_EXECUTABLE AND NPM_EXECUTABLE)
    add_subdirectory(web)
  else()
    message(STATUS "radbake: Node.js or npm not found: the web page is not built")
  endif()
endif()

add_subdirectory(proto)
add_subdirectory(shaders)
add_subdirectory(server)
add_subdirectory(client)
if(RADBAKE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
  add_subdirectory(tests/bench)
endif()
