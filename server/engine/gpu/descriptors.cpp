#include "descriptors.h"

#include <map>

#include <vulkan/vulkan_format_traits.hpp>

#include "spirv_reflect.h"

namespace radbake::gpu {
namespace {

vk::DescriptorType descriptor_type(spirv::ResourceKind kind) {
  switch (kind) {
    case spirv::ResourceKind::storage_buffer: return vk::DescriptorType::eStorageBuffer;
    case spirv::ResourceKind::uniform_buffer: return vk::DescriptorType::eUniformBuffer;
    case spirv::ResourceKind::sampled_image: return vk::DescriptorType::eCombinedImageSampler;
    case spirv::ResourceKind::storage_texel_buffer: return vk::DescriptorType::eStorageTexelBuffer;
  }
  return vk::DescriptorType::eStorageBuffer;
}

vk::Format texel_format(spirv::TexelFormat format) {
  switch (format) {
    case spirv::TexelFormat::rgba32f: return vk::Format::eR32G32B32A32Sfloat;
    case spirv::TexelFormat::r32f: return vk::Format::eR32Sfloat;
    case spirv::TexelFormat::rg32f: return vk::Format::eR32G32Sfloat;
    case spirv::TexelFormat::r32i: return vk::Format::eR32Sint;
    case spirv::TexelFormat::rgba32ui: return vk::Format::eR32G32B32A32Uint;
    case spirv::TexelFormat::r32ui: return vk::Format::eR32Uint;
    case spirv::TexelFormat::rg32ui: return vk::Format::eR32G32Uint;
    case spirv::TexelFormat::unknown: break;
  }
  return vk::Format::eUndefined;
}

// The pipeline stages where shader stages run.
vk::PipelineStageFlags pipeline_stages(vk::ShaderStageFlags stages) {
  vk::PipelineStageFlags out;
  if (stages & vk::ShaderStageFlagBits::eCompute) out |= vk::PipelineStageFlagBits::eComputeShader;
  if (stages & vk::ShaderStageFlagBits::eVertex) out |= vk::PipelineStageFlagBits::eVertexShader;
  if (stages & vk::ShaderStageFlagBits::eTessellationControl) out |= vk::PipelineStageFlagBits::eTessellationControlShader;
  if (stages & vk::ShaderStageFlagBits::eTessellationEvaluation) out |= vk::PipelineStageFlagBits::eTessellationEvaluationShader;
  if (stages & vk::ShaderStageFlagBits::eFragment) out |= vk::PipelineStageFlagBits::eFragmentShader;
  return out;
}

}  // namespace

DescriptorSet::DescriptorSet(const Context& context, std::string pass_name, std::initializer_list<ShaderStage> stages)
    : context_(context), pass_name_(std::move(pass_name)) {
  for (const ShaderStage& stage : stages) {
    const std::string module_name = pass_name_ + " (" + vk::to_string(stage.stage) + ")";
    std::vector<spirv::Binding> reflected;
    try {
      reflected = spirv::reflect(stage.spirv, module_name);
    } catch (const spirv::ReflectError& e) {
      throw VulkanError(e.what());
    }
    for (const spirv::Binding& b : reflected) {
      const vk::DescriptorType type = descriptor_type(b.kind);
      const vk::Format format = texel_format(b.format);
      const auto [it, fresh] = bindings_.try_emplace(
          b.binding, Binding{.type = type, .stages = stage.stage, .name = b.name, .format = format, .reads = b.reads, .writes = b.writes});
      if (fresh) continue;
      const auto what = [](vk::DescriptorType t, vk::Format f) {
        return vk::to_string(t) + (f == vk::Format::eUndefined ? "" : " of " + vk::to_string(f));
      };
      if (it->second.type != type || it->second.format != format)
        throw VulkanError(module_name + ": binding " + std::to_string(b.binding) + " is a " + what(type, format) + " here and a " +
                          what(it->second.type, it->second.format) + " in another stage");
      it->second.stages |= stage.stage;
      it->second.reads = it->second.reads || b.reads;
      it->second.writes = it->second.writes || b.writes;
    }
  }
  std::vector<vk::DescriptorSetLayoutBinding> layout_bindings;
  std::map<vk::DescriptorType, std::uint32_t> counts;
  std::string layout_key;  // the bindings, which are all that makes the layout
  for (const auto& [number, binding] : bindings_) {
    layout_bindings.push_back({.binding = number, .descriptorType = binding.type, .descriptorCount = 1, .stageFlags = binding.stages});
    ++counts[binding.type];
    layout_key += std::to_string(number) + ":" + std::to_string(static_cast<int>(binding.type)) + ":" +
                  std::to_string(static_cast<VkShaderStageFlags>(binding.stages)) + ";";
  }
  const auto& device = context.device();
  layout_ = context.kept<vk::raii::DescriptorSetLayout>(layout_key, [&] {
    return vk::raii::DescriptorSetLayout(
        device, vk::DescriptorSetLayoutCreateInfo{.bindingCount = static_cast<std::uint32_t>(layout_bindings.size()),
                                                  .pBindings = layout_bindings.data()});
  });
  std::vector<vk::DescriptorPoolSize> sizes;
  for (const auto& [type, count] : counts) sizes.push_back({.type = type, .descriptorCount = count});
  if (sizes.empty()) sizes.push_back({.type = vk::DescriptorType::eStorageBuffer, .descriptorCount = 1});
  pool_ = vk::raii::DescriptorPool(device, vk::DescriptorPoolCreateInfo{.flags = vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet,
                                                                        .maxSets = 1,
                                                                        .poolSizeCount = static_cast<std::uint32_t>(sizes.size()),
                                                                        .pPoolSizes = sizes.data()});
  const vk::DescriptorSetLayout handle = layout_;
  set_ = std::move(vk::raii::DescriptorSets(device, vk::DescriptorSetAllocateInfo{.descriptorPool = *pool_,
                                                                                  .descriptorSetCount = 1,
                                                                                  .pSetLayouts = &handle})[0]);
}

DescriptorSet::Binding& DescriptorSet::buffer_binding(std::uint32_t binding) const {
  const auto it = bindings_.find(binding);
  if (it == bindings_.end())
    throw VulkanError(pass_name_ + ": binding " + std::to_string(binding) + " is written but no shader stage declares it");
  it->second.written = true;
  return it->second;
}

std::vector<BufferUse> DescriptorSet::buffer_uses() const {
  std::vector<BufferUse> uses;
  for (const auto& [number, binding] : bindings_) {
    if (binding.type == vk::DescriptorType::eCombinedImageSampler || !binding.buffer) continue;
    const bool uniform = binding.type == vk::DescriptorType::eUniformBuffer;
    uses.push_back({.buffer = binding.buffer,
                    .name = binding.name,
                    .stages = pipeline_stages(binding.stages),
                    .reads = binding.reads ? (uniform ? vk::AccessFlagBits::eUniformRead : vk::AccessFlagBits::eShaderRead) : vk::AccessFlags{},
                    .writes = binding.writes ? vk::AccessFlags{vk::AccessFlagBits::eShaderWrite} : vk::AccessFlags{}});
  }
  return uses;
}

vk::DescriptorSet DescriptorSet::set() const {
  for (const auto& [number, binding] : bindings_)
    if (!binding.written)
      throw VulkanError(pass_name_ + ": binding " + std::to_string(number) + " (" + vk::to_string(binding.type) + ") is never written");
  return *set_;
}

void DescriptorSet::write_buffer(std::uint32_t binding, const Buffer& buffer) const {
  Binding& declared = buffer_binding(binding);
  declared.buffer = &buffer;
  if (declared.type == vk::DescriptorType::eStorageTexelBuffer) {
    // Not every format need be a storage texel buffer on every device (lavapipe has all the
    // passes use): one a device lacks fails here, named, not in the driver.
    if (!(context_.physical_device().getFormatProperties(declared.format).bufferFeatures & vk::FormatFeatureFlagBits::eStorageTexelBuffer))
      throw VulkanError(pass_name_ + ": binding " + std::to_string(binding) + " (" + declared.name + ") is a texel buffer of " +
                        vk::to_string(declared.format) + ", which " + context_.device_name() + " cannot bind as one");
    const vk::DeviceSize texel = vk::blockSize(declared.format);
    const vk::DeviceSize texels = buffer.size / texel;
    if (texels > context_.max_texel_buffer_elements())
      throw VulkanError(pass_name_ + ": binding " + std::to_string(binding) + " (" + declared.name + ") would view " + std::to_string(texels) +
                        " texels of " + vk::to_string(declared.format) + ", more than the device's " +
                        std::to_string(context_.max_texel_buffer_elements()));
    declared.view = vk::raii::BufferView(context_.device(), vk::BufferViewCreateInfo{.buffer = *buffer.buffer,
                                                                                     .format = declared.format,
                                                                                     .offset = 0,
                                                                                     .range = texels * texel});
    const vk::BufferView view = *declared.view;
    context_.device().updateDescriptorSets(vk::WriteDescriptorSet{.dstSet = *set_, .dstBinding = binding, .descriptorCount = 1,
                                                                  .descriptorType = declared.type, .pTexelBufferView = &view},
                                           nullptr);
    return;
  }
  if (declared.type != vk::DescriptorType::eStorageBuffer && declared.type != vk::DescriptorType::eUniformBuffer)
    throw VulkanError(pass_name_ + ": binding " + std::to_string(binding) + " (" + declared.name + ") is a " + vk::to_string(declared.type) +
                      ", not a buffer");
  const vk::DescriptorBufferInfo info{.buffer = *buffer.buffer, .offset = 0, .range = VK_WHOLE_SIZE};
  context_.device().updateDescriptorSets(vk::WriteDescriptorSet{.dstSet = *set_, .dstBinding = binding, .descriptorCount = 1,
                                                                .descriptorType = declared.type, .pBufferInfo = &info},
                                         nullptr);
}

vk::PipelineLayout make_pipeline_layout(const Context& context, const DescriptorSet& set, vk::ShaderStageFlags push_stages,
                                        std::uint32_t push_size) {
  const std::string key = "set:" + kept_key(set.layout()) + "|push:" + std::to_string(static_cast<VkShaderStageFlags>(push_stages)) +
                          ":" + std::to_string(push_size);
  return context.kept<vk::raii::PipelineLayout>(key, [&] {
    const vk::PushConstantRange push{.stageFlags = push_stages, .offset = 0, .size = push_size};
    const vk::DescriptorSetLayout layout = set.layout();
    return vk::raii::PipelineLayout(context.device(), vk::PipelineLayoutCreateInfo{.setLayoutCount = 1, .pSetLayouts = &layout,
                                                                                   .pushConstantRangeCount = 1,
                                                                                   .pPushConstantRanges = &push});
  });
}

std::string specialization_key(const vk::SpecializationInfo* specialization) {
  if (!specialization) return "none";
  std::string key;
  for (std::uint32_t e = 0; e < specialization->mapEntryCount; ++e) {
    const vk::SpecializationMapEntry& entry = specialization->pMapEntries[e];
    key += std::to_string(entry.constantID) + "@" + std::to_string(entry.offset) + "+" + std::to_string(entry.size) + ",";
  }
  const auto* data = static_cast<const unsigned char*>(specialization->pData);
  static constexpr char kHex[] = "0123456789abcdef";
  for (std::size_t b = 0; b < specialization->dataSize; ++b) key += {kHex[data[b] >> 4], kHex[data[b] & 15]};
  return key;
}

vk::Pipeline make_compute_pipeline(const Context& context, vk::PipelineLayout layout, std::span<const std::uint32_t> spirv,
                                   const vk::SpecializationInfo* specialization) {
  const std::string key = "layout:" + kept_key(layout) + "|" + kept_key(spirv) + "|spec:" + specialization_key(specialization);
  return context.kept<vk::raii::Pipeline>(key, [&] {
    const vk::raii::ShaderModule module = context.create_shader(spirv);
    return vk::raii::Pipeline(context.device(), context.pipeline_cache(),
                              vk::ComputePipelineCreateInfo{.stage = {.stage = vk::ShaderStageFlagBits::eCompute,
                                                                      .module = *module,
                                                                      .pName = "main",
                                                                      .pSpecializationInfo = specialization},
                                                            .layout = layout});
  });
}

}  // namespace radbake::gpu
