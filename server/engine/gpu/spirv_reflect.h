// The descriptor bindings a SPIR-V module declares, read from the module itself (niagara
// reflects its layouts the same way). Plain C++ with no Vulkan: it runs at build time too, where
// shaders/tools/spirv_bindings.cpp turns each module's bindings into named constants, so that a
// binding is declared once, in its GLSL, and one the C++ names but the shader lost fails the build.
#pragma once

#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace radbake::spirv {

// storage_texel_buffer: GLSL `layout(rgba32f) uniform imageBuffer`, a buffer read and written as
// texels of its declared format.
enum class ResourceKind { storage_buffer, uniform_buffer, sampled_image, storage_texel_buffer };

// The texel formats a storage texel buffer may declare (SPIR-V's Image Format numbers).
enum class TexelFormat : std::uint32_t { unknown = 0, rgba32f = 1, r32f = 3, rg32f = 6, r32i = 24, rgba32ui = 30, r32ui = 33, rg32ui = 35 };

struct Binding {
  std::uint32_t binding = 0;
  ResourceKind kind = ResourceKind::storage_buffer;
  std::string name;       // the block's type name (ShotFactor) or the variable's (id_maps)
  bool reads = true;      // false: every member is writeonly (NonReadable)
  bool writes = false;    // true: a storage buffer or texel buffer not declared readonly (NonWritable)
  TexelFormat format = TexelFormat::unknown;  // a storage texel buffer's
};

struct ReflectError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Every resource variable of descriptor set 0 in `spirv`, by binding number. Throws ReflectError
// naming `module_name` for a malformed module, another descriptor set, an array of descriptors or
// a resource kind the passes do not use (storage and uniform buffers, combined image samplers,
// storage texel buffers of the formats above).
std::vector<Binding> reflect(std::span<const std::uint32_t> spirv, const std::string& module_name);

}  // namespace radbake::spirv
