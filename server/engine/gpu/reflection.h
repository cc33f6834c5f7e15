// The descriptor bindings a SPIR-V module declares, read from the module itself, so that a pass's
// layout is written once: in its GLSL. (niagara reflects its layouts the same way.)
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "context.h"

namespace radbake::gpu {

struct ReflectedBinding {
  std::uint32_t binding = 0;
  vk::DescriptorType type = vk::DescriptorType::eStorageBuffer;
};

// Every resource variable of descriptor set 0 in `spirv`, by binding number. Throws VulkanError
// naming `module_name` for a malformed module, another descriptor set, an array of descriptors or
// a resource kind the passes do not use (the passes use storage and uniform buffers and combined
// image samplers).
std::vector<ReflectedBinding> reflect_bindings(std::span<const std::uint32_t> spirv, const std::string& module_name);

}  // namespace radbake::gpu
