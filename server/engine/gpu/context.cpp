#include "context.h"

#include <algorithm>
#include <array>
#include <cstdlib>
#include <cstring>
#include <string_view>

namespace radbake::gpu {
namespace {

constexpr const char* kValidationLayer = "VK_LAYER_KHRONOS_validation";

bool has_layer(const vk::raii::Context& loader, const char* name) {
  for (const auto& layer : loader.enumerateInstanceLayerProperties())
    if (std::string_view(layer.layerName) == name) return true;
  return false;
}

}  // namespace

VkBool32 VKAPI_PTR Context::on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity, VkDebugUtilsMessageTypeFlagsEXT,
                                       const VkDebugUtilsMessengerCallbackDataEXT* data, void* user) {
  auto* self = static_cast<Context*>(user);
  std::string text = std::string(severity >= VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT ? "error: " : "warning: ") +
                     (data && data->pMessage ? data->pMessage : "(no message)");
  // The pass it happened in (PassLabel), innermost label last.
  if (data && data->cmdBufLabelCount > 0) {
    text += " [pass:";
    for (std::uint32_t i = 0; i < data->cmdBufLabelCount; ++i) text += std::string(" ") + data->pCmdBufLabels[i].pLabelName;
    text += "]";
  }
  std::lock_guard lock(self->messages_mutex_);
  self->messages_.push_back(text);
  return VK_FALSE;
}

PassLabel::PassLabel(const Context& context, const vk::raii::CommandBuffer& cmd, const char* name) {
  if (!context.labels()) return;
  cmd.beginDebugUtilsLabelEXT(vk::DebugUtilsLabelEXT{.pLabelName = name});
  cmd_ = &cmd;
}

PassLabel::~PassLabel() {
  if (cmd_) cmd_->endDebugUtilsLabelEXT();
}

namespace {

// Why pipeline cache data cannot be from this device and driver; empty when its header matches.
std::string pipeline_cache_mismatch(std::span<const std::byte> data, const vk::PhysicalDeviceProperties& device) {
  VkPipelineCacheHeaderVersionOne header{};
  if (data.size() < sizeof(header)) return "shorter than a pipeline cache header (" + std::to_string(data.size()) + " bytes)";
  std::memcpy(&header, data.data(), sizeof(header));
  if (header.headerVersion != VK_PIPELINE_CACHE_HEADER_VERSION_ONE || header.headerSize < sizeof(header) || header.headerSize > data.size())
    return "not a pipeline cache (header version " + std::to_string(header.headerVersion) + ", size " + std::to_string(header.headerSize) + ")";
  if (header.vendorID != device.vendorID || header.deviceID != device.deviceID) return "made on another device";
  if (std::memcmp(header.pipelineCacheUUID, device.pipelineCacheUUID.data(), VK_UUID_SIZE) != 0)
    return "made by another driver or driver version";
  return "";
}

}  // namespace

Context::Context(const ContextOptions& options) {
  const vk::ApplicationInfo app{.pApplicationName = "radbake", .applicationVersion = 1, .pEngineName = "radbake",
                                .engineVersion = 1, .apiVersion = VK_API_VERSION_1_1};
  std::vector<const char*> layers, extensions;
  if (options.validation) {
    if (!has_layer(loader_, kValidationLayer))
      throw VulkanError("validation requested but VK_LAYER_KHRONOS_validation is not installed (vulkan-validationlayers)");
    layers.push_back(kValidationLayer);
    extensions.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
    extensions.push_back(VK_EXT_VALIDATION_FEATURES_EXTENSION_NAME);  // provided by the layer
  }
  const vk::DebugUtilsMessengerCreateInfoEXT messenger_info{
      .messageSeverity = vk::DebugUtilsMessageSeverityFlagBitsEXT::eWarning | vk::DebugUtilsMessageSeverityFlagBitsEXT::eError,
      .messageType = vk::DebugUtilsMessageTypeFlagBitsEXT::eGeneral | vk::DebugUtilsMessageTypeFlagBitsEXT::eValidation |
                     vk::DebugUtilsMessageTypeFlagBitsEXT::ePerformance,
      .pfnUserCallback = &Context::on_message,
      .pUserData = this};
  // Synchronization validation on request: a missing barrier between passes (the orchestrator
  // derives them, pass_sequence.h) is reported like any other error.
  const std::array<vk::ValidationFeatureEnableEXT, 1> enabled_checks = {vk::ValidationFeatureEnableEXT::eSynchronizationValidation};
  const vk::ValidationFeaturesEXT validation_features{.pNext = &messenger_info,
                                           .enabledValidationFeatureCount = enabled_checks.size(),
                                           .pEnabledValidationFeatures = enabled_checks.data()};
  // Chained into instance creation so messages from vkCreateInstance itself are caught too.
  const void* instance_next = nullptr;
  if (options.validation) instance_next = options.synchronization_validation ? static_cast<const void*>(&validation_features) : &messenger_info;
  const vk::InstanceCreateInfo instance_info{.pNext = instance_next,
                                             .pApplicationInfo = &app,
                                             .enabledLayerCount = static_cast<std::uint32_t>(layers.size()),
                                             .ppEnabledLayerNames = layers.data(),
                                             .enabledExtensionCount = static_cast<std::uint32_t>(extensions.size()),
                                             .ppEnabledExtensionNames = extensions.data()};
  instance_ = vk::raii::Instance(loader_, instance_info);
  if (options.validation) messenger_ = vk::raii::DebugUtilsMessengerEXT(instance_, messenger_info);
  labels_ = options.validation;

  vk::raii::PhysicalDevices devices(instance_);
  if (devices.empty()) throw VulkanError("no Vulkan device (install mesa-vulkan-drivers for lavapipe)");
  std::string wanted = options.device;
  if (wanted.empty())
    if (const char* env = std::getenv("RADBAKE_DEVICE")) wanted = env;
  int chosen = -1;
  if (!wanted.empty()) {
    for (std::size_t i = 0; i < devices.size() && chosen < 0; ++i)
      if (std::string(devices[i].getProperties().deviceName.data()).find(wanted) != std::string::npos ||
          wanted == std::to_string(i))
        chosen = static_cast<int>(i);
    if (chosen < 0) throw VulkanError("no Vulkan device matches '" + wanted + "'");
  } else {
    // Discrete GPU, then integrated or virtual, then the CPU (lavapipe) as the fallback.
    auto rank = [](vk::PhysicalDeviceType type) {
      switch (type) {
        case vk::PhysicalDeviceType::eDiscreteGpu: return 0;
        case vk::PhysicalDeviceType::eIntegratedGpu: return 1;
        case vk::PhysicalDeviceType::eVirtualGpu: return 2;
        case vk::PhysicalDeviceType::eCpu: return 3;
        default: return 4;
      }
    };
    for (std::size_t i = 0; i < devices.size(); ++i)
      if (chosen < 0 || rank(devices[i].getProperties().deviceType) < rank(devices[chosen].getProperties().deviceType))
        chosen = static_cast<int>(i);
  }
  physical_ = std::move(devices[static_cast<std::size_t>(chosen)]);
  const auto properties = physical_.getProperties();
  device_name_ = properties.deviceName.data();

  const auto families = physical_.getQueueFamilyProperties();
  const auto family = std::find_if(families.begin(), families.end(), [](const vk::QueueFamilyProperties& f) {
    return (f.queueFlags & vk::QueueFlagBits::eCompute) && (f.queueFlags & vk::QueueFlagBits::eGraphics);
  });
  if (family == families.end()) throw VulkanError(device_name_ + ": no queue family with graphics and compute");
  queue_family_ = static_cast<std::uint32_t>(family - families.begin());
  if (family->timestampValidBits > 0) timestamp_period_ns_ = properties.limits.timestampPeriod;
  max_texel_buffer_elements_ = properties.limits.maxTexelBufferElements;
  if (options.max_texel_buffer_elements > 0) max_texel_buffer_elements_ = std::min(max_texel_buffer_elements_, options.max_texel_buffer_elements);
  discrete_ = properties.deviceType == vk::PhysicalDeviceType::eDiscreteGpu;

  // The visibility pass cuts triangles by the angle they subtend (tessellation shaders), clips at
  // the shooter's plane (clip distances) and marks the triangles it sees from the fragment shader
  // (fragment stores and atomics).
  const vk::PhysicalDeviceFeatures available = physical_.getFeatures();
  if (!available.tessellationShader || !available.shaderClipDistance || !available.fragmentStoresAndAtomics)
    throw VulkanError(device_name_ + ": needs tessellationShader, shaderClipDistance and fragmentStoresAndAtomics");
  // The receivers pass sums each workgroup's factors with subgroupAdd (shaders/receivers.comp.glsl);
  // the selection reduces its spans by subgroupShuffleDown (shaders/unshot_power.comp.glsl); the
  // cast pass gathers the blocks it tests by subgroupBallot (shaders/visibility_cast.comp.glsl).
  const auto subgroups = physical_.getProperties2<vk::PhysicalDeviceProperties2, vk::PhysicalDeviceSubgroupProperties>()
                             .get<vk::PhysicalDeviceSubgroupProperties>();
  if (!(subgroups.supportedStages & vk::ShaderStageFlagBits::eCompute) ||
      !(subgroups.supportedOperations & vk::SubgroupFeatureFlagBits::eArithmetic) ||
      !(subgroups.supportedOperations & vk::SubgroupFeatureFlagBits::eShuffleRelative) ||
      !(subgroups.supportedOperations & vk::SubgroupFeatureFlagBits::eBallot))
    throw VulkanError(device_name_ +
                      ": needs subgroup arithmetic, ballots and relative shuffles in compute shaders (Vulkan 1.1 subgroup operations)");
  subgroup_size_ = subgroups.subgroupSize;
  // The visibility maps are buffers in which every path (the draws' fragment stage and both
  // compute rasterisers) keeps the nearest triangle per pixel with a 64-bit atomicMin.
  const auto device_extension_list = physical_.enumerateDeviceExtensionProperties();
  const bool has_atomic_int64 = std::any_of(device_extension_list.begin(), device_extension_list.end(), [](const vk::ExtensionProperties& e) {
    return std::string_view(e.extensionName.data()) == VK_KHR_SHADER_ATOMIC_INT64_EXTENSION_NAME;
  });
  if (!has_atomic_int64 || !available.shaderInt64 ||
      physical_.getFeatures2<vk::PhysicalDeviceFeatures2, vk::PhysicalDeviceShaderAtomicInt64Features>()
              .get<vk::PhysicalDeviceShaderAtomicInt64Features>()
              .shaderBufferInt64Atomics != VK_TRUE)
    throw VulkanError(device_name_ + ": needs 64-bit storage-buffer atomics (VK_KHR_shader_atomic_int64, shaderBufferInt64Atomics)");
  const vk::PhysicalDeviceFeatures features{.tessellationShader = VK_TRUE, .fragmentStoresAndAtomics = VK_TRUE,
                                            .shaderClipDistance = VK_TRUE, .shaderInt64 = VK_TRUE};
  const vk::PhysicalDeviceShaderAtomicInt64Features atomic_int64{.shaderBufferInt64Atomics = VK_TRUE};
  const std::array<const char*, 1> device_extensions = {VK_KHR_SHADER_ATOMIC_INT64_EXTENSION_NAME};
  const float priority = 1.0f;
  const vk::DeviceQueueCreateInfo queue_info{.queueFamilyIndex = queue_family_, .queueCount = 1, .pQueuePriorities = &priority};
  device_ = vk::raii::Device(physical_, vk::DeviceCreateInfo{.pNext = &atomic_int64,
                                                             .queueCreateInfoCount = 1, .pQueueCreateInfos = &queue_info,
                                                             .enabledExtensionCount = 1u,
                                                             .ppEnabledExtensionNames = device_extensions.data(),
                                                             .pEnabledFeatures = &features});
  queue_ = device_.getQueue(queue_family_, 0);
  pool_ = vk::raii::CommandPool(device_, vk::CommandPoolCreateInfo{.flags = vk::CommandPoolCreateFlagBits::eResetCommandBuffer,
                                                                   .queueFamilyIndex = queue_family_});
  command_ = std::move(vk::raii::CommandBuffers(device_, vk::CommandBufferAllocateInfo{.commandPool = *pool_,
                                                                                      .level = vk::CommandBufferLevel::ePrimary,
                                                                                      .commandBufferCount = 1})[0]);
  fence_ = vk::raii::Fence(device_, vk::FenceCreateInfo{});

  // A driver must ignore cache data it cannot use, but not every driver checks more than the
  // header's version, and data from another device is never of use: check the header
  // (VkPipelineCacheHeaderVersionOne) against this device before handing any over.
  std::span<const std::byte> initial;
  if (options.pipeline_cache.empty()) {
    pipeline_cache_origin_ = "empty";
  } else if (const std::string mismatch = pipeline_cache_mismatch(options.pipeline_cache, properties); !mismatch.empty()) {
    pipeline_cache_origin_ = "ignored: " + mismatch;
  } else {
    initial = options.pipeline_cache;
    pipeline_cache_origin_ = std::to_string(initial.size()) + " bytes given";
  }
  pipeline_cache_ = vk::raii::PipelineCache(device_, vk::PipelineCacheCreateInfo{.initialDataSize = initial.size(), .pInitialData = initial.data()});
}

std::vector<std::byte> Context::pipeline_cache_data() const {
  const std::vector<std::uint8_t> data = pipeline_cache_.getData();
  const auto* first = reinterpret_cast<const std::byte*>(data.data());
  return {first, first + data.size()};
}

std::string describe_vulkan_failure(const std::exception& error) {
  if (const auto* system = dynamic_cast<const vk::SystemError*>(&error)) {
    const auto result = static_cast<vk::Result>(system->code().value());
    if (result == vk::Result::eErrorDeviceLost) return std::string("the GPU device was lost (") + error.what() + ")";
    if (result == vk::Result::eErrorOutOfDeviceMemory || result == vk::Result::eErrorOutOfHostMemory)
      return std::string("the GPU ran out of memory (") + error.what() + "); try a smaller lightmap.resolution or gpu.visibility_resolution";
  }
  return error.what();
}

Buffer Context::create_buffer(vk::DeviceSize size, vk::BufferUsageFlags usage, Memory memory) const {
  Buffer out;
  out.size = size;
  // Device memory is reached only by transfers (upload, download, fill); any buffer may be copied
  // out by the opt-in dump (pass_sequence.h).
  usage |= vk::BufferUsageFlagBits::eTransferSrc;
  if (usage & vk::BufferUsageFlagBits::eStorageBuffer) usage |= vk::BufferUsageFlagBits::eStorageTexelBuffer;
  if (memory == Memory::device) usage |= vk::BufferUsageFlagBits::eTransferDst;
  out.buffer = vk::raii::Buffer(device_, vk::BufferCreateInfo{.size = size, .usage = usage, .sharingMode = vk::SharingMode::eExclusive});
  const vk::MemoryRequirements needs = out.buffer.getMemoryRequirements();
  const auto properties = physical_.getMemoryProperties();
  const vk::MemoryPropertyFlags wanted = memory == Memory::device
                                             ? vk::MemoryPropertyFlags(vk::MemoryPropertyFlagBits::eDeviceLocal)
                                             : vk::MemoryPropertyFlagBits::eHostVisible | vk::MemoryPropertyFlagBits::eHostCoherent;
  std::uint32_t type = UINT32_MAX;
  for (std::uint32_t i = 0; i < properties.memoryTypeCount && type == UINT32_MAX; ++i)
    if ((needs.memoryTypeBits & (1u << i)) && (properties.memoryTypes[i].propertyFlags & wanted) == wanted) type = i;
  if (type == UINT32_MAX)
    throw VulkanError(device_name_ + (memory == Memory::device ? ": no device-local memory for a buffer" : ": no host-visible coherent memory for a buffer"));
  out.memory = vk::raii::DeviceMemory(device_, vk::MemoryAllocateInfo{.allocationSize = needs.size, .memoryTypeIndex = type});
  out.buffer.bindMemory(*out.memory, 0);
  if (memory == Memory::host) out.mapped = out.memory.mapMemory(0, size);
  return out;
}

void Context::upload(const Buffer& buffer, std::span<const std::byte> bytes, vk::DeviceSize offset) const {
  if (bytes.empty()) return;
  if (offset + bytes.size() > buffer.size) throw VulkanError("upload: " + std::to_string(bytes.size()) + " bytes do not fit the buffer");
  if (buffer.mapped) {
    std::memcpy(static_cast<std::byte*>(buffer.mapped) + offset, bytes.data(), bytes.size());
    return;
  }
  const Buffer staging = create_buffer(bytes.size(), vk::BufferUsageFlagBits::eTransferSrc);
  std::memcpy(staging.mapped, bytes.data(), bytes.size());
  submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    cmd.copyBuffer(*staging.buffer, *buffer.buffer, vk::BufferCopy{.srcOffset = 0, .dstOffset = offset, .size = bytes.size()});
    // Whatever reads the buffer next, in a later submission, sees the copy.
    const vk::MemoryBarrier done{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                 .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eAllCommands, {}, done, nullptr, nullptr);
  });
}

std::vector<std::byte> Context::download_regions(const Buffer& buffer, std::span<const Region> regions) const {
  vk::DeviceSize total = 0;
  for (const Region& r : regions) {
    if (r.offset + r.size > buffer.size) throw VulkanError("download: a region lies outside the buffer");
    total += r.size;
  }
  std::vector<std::byte> out(total);
  if (total == 0) return out;
  if (buffer.mapped) {
    std::size_t at = 0;
    for (const Region& r : regions) std::memcpy(out.data() + at, static_cast<const std::byte*>(buffer.mapped) + r.offset, r.size), at += r.size;
    return out;
  }
  const Buffer staging = create_buffer(total, vk::BufferUsageFlagBits::eTransferDst);
  std::vector<vk::BufferCopy> copies;
  vk::DeviceSize at = 0;
  for (const Region& r : regions)
    if (r.size > 0) copies.push_back({.srcOffset = r.offset, .dstOffset = at, .size = r.size}), at += r.size;
  submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    // Earlier submissions' shader writes are complete (each waits for its fence) but must be
    // made available to the transfer.
    const vk::MemoryBarrier before{.srcAccessMask = vk::AccessFlagBits::eShaderWrite | vk::AccessFlagBits::eTransferWrite,
                                   .dstAccessMask = vk::AccessFlagBits::eTransferRead};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eAllCommands, vk::PipelineStageFlagBits::eTransfer, {}, before, nullptr, nullptr);
    cmd.copyBuffer(*buffer.buffer, *staging.buffer, copies);
    const vk::MemoryBarrier to_host{.srcAccessMask = vk::AccessFlagBits::eTransferWrite, .dstAccessMask = vk::AccessFlagBits::eHostRead};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eHost, {}, to_host, nullptr, nullptr);
  });
  std::memcpy(out.data(), staging.mapped, total);
  return out;
}

void Context::download(const Buffer& buffer, std::span<std::byte> bytes, vk::DeviceSize offset) const {
  const Region region{.offset = offset, .size = bytes.size()};
  const std::vector<std::byte> got = download_regions(buffer, std::span(&region, 1));
  std::memcpy(bytes.data(), got.data(), got.size());
}

void Context::fill(const Buffer& buffer, std::uint32_t value) const {
  if (buffer.mapped) {
    std::fill_n(static_cast<std::uint32_t*>(buffer.mapped), buffer.size / sizeof(std::uint32_t), value);
    return;
  }
  submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    cmd.fillBuffer(*buffer.buffer, 0, VK_WHOLE_SIZE, value);
    const vk::MemoryBarrier done{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                 .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eAllCommands, {}, done, nullptr, nullptr);
  });
}

std::string kept_key(std::span<const std::uint32_t> spirv) {
  const std::string_view words(reinterpret_cast<const char*>(spirv.data()), spirv.size_bytes());
  return "spirv:" + std::to_string(spirv.size()) + ":" + std::to_string(std::hash<std::string_view>{}(words));
}

vk::raii::ShaderModule Context::create_shader(std::span<const std::uint32_t> spirv) const {
  return vk::raii::ShaderModule(device_, vk::ShaderModuleCreateInfo{.codeSize = spirv.size_bytes(), .pCode = spirv.data()});
}

void Context::submit_and_wait(const std::function<void(const vk::raii::CommandBuffer&)>& record) const {
  std::lock_guard lock(submit_mutex_);
  const vk::raii::CommandBuffer& cmd = command_;
  cmd.reset();
  cmd.begin(vk::CommandBufferBeginInfo{.flags = vk::CommandBufferUsageFlagBits::eOneTimeSubmit});
  record(cmd);
  cmd.end();
  device_.resetFences(*fence_);
  const vk::CommandBuffer handle = *cmd;
  queue_.submit(vk::SubmitInfo{.commandBufferCount = 1, .pCommandBuffers = &handle}, *fence_);
  VK_CHECK(device_.waitForFences(*fence_, VK_TRUE, UINT64_MAX));
}

std::vector<std::string> Context::validation_messages() const {
  std::lock_guard lock(messages_mutex_);
  return messages_;
}

}  // namespace radbake::gpu
