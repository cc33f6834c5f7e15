# Every shaders/<pass>.<stage>.glsl becomes SPIR-V at build time (glslangValidator, with the
# included files tracked through a depfile), then a generated header (tools/spirv_bindings.cpp)
# that embeds it as a uint32_t array named <pass>_<stage>_spv and names its descriptor bindings in
# namespace <pass>_<stage>_binding: the binding numbers are written once, in the GLSL.
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)
# A host tool that runs at build time, with the reflection the GPU context uses at run time.
add_executable(spirv_bindings tools/spirv_bindings.cpp ${PROJECT_SOURCE_DIR}/server/engine/gpu/spirv_reflect.cpp)
target_include_directories(spirv_bindings PRIVATE ${PROJECT_SOURCE_DIR}/server/engine/gpu)
file(GLOB shader_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.glsl)
set(generated_dir ${CMAKE_CURRENT_BINARY_DIR}/include/shaders)
set(generated_headers "")
foreach(source ${shader_sources})
  get_filename_component(name ${source} NAME)               # pass.stage.glsl
  string(REGEX REPLACE "\\.glsl$" "" stem ${name})         # pass.stage
  string(REGEX MATCH "[^.]+$" stage ${stem})               # stage
  string(REPLACE "." "_" symbol ${stem})
  set(header ${generated_dir}/${stem}.h)
  set(module ${generated_dir}/${stem}.spv)
  add_custom_command(
    OUTPUT ${header} ${module}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${generated_dir}
    COMMAND ${GLSLANG_VALIDATOR} --quiet --target-env vulkan1.1 -S ${stage} -I${CMAKE_CURRENT_SOURCE_DIR}
            --depfile ${header}.d -o ${module} ${source}
    COMMAND spirv_bindings ${module} ${symbol} ${header}
    DEPENDS ${source} spirv_bindings
    DEPFILE ${header}.d
    COMMENT "SPIR-V ${name}"
    VERBATIM)
  list(APPEND generated_headers ${header})
endforeach()
add_custom_target(radbake_shaders DEPENDS ${generated_headers})
add_library(radbake_shader_headers INTERFACE)
add_dependencies(radbake_shader_headers radbake_shaders)
target_include_directories(radbake_shader_headers INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/include ${CMAKE_CURRENT_SOURCE_DIR})
