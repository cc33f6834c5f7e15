# Every shaders/<pass>.<stage>.glsl becomes SPIR-V at build time, embedded in the binary as a
# uint32_t array named <pass>_<stage>_spv in a generated header (glslangValidator --vn), with
# the included files tracked through a depfile.
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)
file(GLOB shader_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.glsl)
set(generated_dir ${CMAKE_CURRENT_BINARY_DIR}/include/shaders)
set(generated_headers "")
foreach(source ${shader_sources})
  get_filename_component(name ${source} NAME)               # pass.stage.glsl
  string(REGEX REPLACE "\\.glsl$" "" stem ${name})         # pass.stage
  string(REGEX MATCH "[^.]+$" stage ${stem})               # stage
  string(REPLACE "." "_" symbol ${stem})
  set(header ${generated_dir}/${stem}.h)
  add_custom_command(
    OUTPUT ${header}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${generated_dir}
    COMMAND ${GLSLANG_VALIDATOR} --quiet --target-env vulkan1.1 -S ${stage} -I${CMAKE_CURRENT_SOURCE_DIR}
            --depfile ${header}.d --vn ${symbol}_spv -o ${header} ${source}
    DEPENDS ${source}
    DEPFILE ${header}.d
    COMMENT "SPIR-V ${name}"
    VERBATIM)
  list(APPEND generated_headers ${header})
endforeach()
add_custom_target(radbake_shaders DEPENDS ${generated_headers})
add_library(radbake_shader_headers INTERFACE)
add_dependencies(radbake_shader_headers radbake_shaders)
target_include_directories(radbake_shader_headers INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/include ${CMAKE_CURRENT_SOURCE_DIR})
