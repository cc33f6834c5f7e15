// A headless Vulkan context: instance (no surface extensions), one device with a compute-capable
// queue, a command pool. Created once and reused across bakes; the daemon will hold several.
// Every object is owned by vulkan.hpp's RAII wrappers; failures throw (never abort the process).
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <typeinfo>
#include <vector>

#define VULKAN_HPP_NO_CONSTRUCTORS
#include <vulkan/vulkan_raii.hpp>

namespace radbake::gpu {

class VulkanError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Context;

// A debug label around one pass's commands, while it lives: validation messages and capture
// tools (RenderDoc, Nsight) then name the pass. Nothing without VK_EXT_debug_utils.
class PassLabel {
 public:
  PassLabel(const Context& context, const vk::raii::CommandBuffer& cmd, const char* name);
  ~PassLabel();
  PassLabel(const PassLabel&) = delete;
  PassLabel& operator=(const PassLabel&) = delete;

 private:
  const vk::raii::CommandBuffer* cmd_ = nullptr;
};

// vulkan.hpp throws vk::SystemError for every error code. VK_CHECK is for the calls whose other
// results matter too (a wait that timed out, a raw C entry point): anything but success throws
// VulkanError with the call's text, the result's name, file and line.
#define VK_CHECK(call)                                                                                     \
  do {                                                                                                     \
    const auto vk_check_result = static_cast<vk::Result>(call);                                            \
    if (vk_check_result != vk::Result::eSuccess)                                                           \
      throw ::radbake::gpu::VulkanError(std::string(#call) + " returned " + vk::to_string(vk_check_result) + \
                                        " (" + __FILE__ + ":" + std::to_string(__LINE__) + ")");          \
  } while (0)

// The result name of a vk::SystemError or VulkanError, for messages: "ErrorDeviceLost", ...
std::string describe_vulkan_failure(const std::exception& error);

struct ContextOptions {
  // Substring of the device name, or its index in enumeration order; empty: $RADBAKE_DEVICE, then
  // the first discrete GPU, then any GPU, then lavapipe (a CPU device).
  std::string device;
  bool validation = false;  // Khronos validation layer; every message is recorded
  // With validation: the layer's synchronization validation too, so a missing barrier is an
  // error. For contexts that live as long as the process (the tests' shared one): the layer
  // leaks a few KB when an instance with it is destroyed, and unloads itself, so LeakSanitizer
  // cannot even name it.
  bool synchronization_validation = false;
  // What an earlier context's pipeline_cache_data() returned (read from a file by its owner):
  // pipelines it compiled are not compiled again. Data made by another device, driver or
  // driver version is ignored (pipeline_cache_origin() says so); empty: start with none.
  std::vector<std::byte> pipeline_cache = {};
  // Below the device's maxTexelBufferElements: acts as a device with that limit (0: the device's),
  // for tests of what a smaller device does.
  std::uint32_t max_texel_buffer_elements = 0;
};

// Where a buffer lives. Host: host-visible and coherent, persistently mapped, read and written
// by the host in place (lavapipe's memory is all of this kind, and small per-batch buffers stay
// here everywhere). Device: device-local and never mapped; the host reaches it only through
// Context::upload / download / fill, which stage through a host buffer. A discrete GPU reads
// its own memory many times faster than host memory across the bus.
enum class Memory { host, device };

// A storage buffer (by default); `mapped` is null for device memory.
struct Buffer {
  vk::raii::Buffer buffer = nullptr;
  vk::raii::DeviceMemory memory = nullptr;
  vk::DeviceSize size = 0;
  void* mapped = nullptr;

  template <typename T>
  std::span<T> as() const { return {static_cast<T*>(mapped), static_cast<std::size_t>(size / sizeof(T))}; }
};

// A key for Context::kept that stands for SPIR-V words: their count and a hash of them (the
// words themselves may be a temporary a test compiled, so not their address).
std::string kept_key(std::span<const std::uint32_t> spirv);
// A key for a Vulkan handle kept by the context (its value is stable while the context lives).
template <typename Handle>
std::string kept_key(Handle handle) {
  return std::to_string(reinterpret_cast<std::uintptr_t>(static_cast<typename Handle::CType>(handle)));
}

class Context {
 public:
  explicit Context(const ContextOptions& options = {});

  const vk::raii::Device& device() const { return device_; }
  const std::string& device_name() const { return device_name_; }

  const vk::raii::PhysicalDevice& physical_device() const { return physical_; }
  // Nanoseconds per timestamp tick; 0 when the queue has no timestamps.
  double timestamp_period_ns() const { return timestamp_period_ns_; }
  // Invocations per subgroup in compute shaders (8 on lavapipe).
  std::uint32_t subgroup_size() const { return subgroup_size_; }
  // Subgroups in a compute workgroup of `invocations` (gl_NumSubgroups): the pipelines ask for no
  // subgroup size control, so their subgroups have the device's subgroupSize.
  std::uint32_t subgroups_per_workgroup(std::uint32_t invocations) const { return std::max<std::uint32_t>(invocations / subgroup_size_, 1); }
  // The most texels one texel-buffer view may hold (maxTexelBufferElements; 2^27 on lavapipe).
  std::uint32_t max_texel_buffer_elements() const { return max_texel_buffer_elements_; }

  // A storage buffer may also be bound as a storage texel buffer (DescriptorSet::write_buffer).
  Buffer create_buffer(vk::DeviceSize size, vk::BufferUsageFlags usage = vk::BufferUsageFlagBits::eStorageBuffer,
                       Memory memory = Memory::host) const;
  // Host <-> buffer transfers that work for either memory: a host buffer is copied in place, a
  // device buffer through a staging buffer and one submission (so not inside a recording).
  void upload(const Buffer& buffer, std::span<const std::byte> bytes, vk::DeviceSize offset = 0) const;
  void download(const Buffer& buffer, std::span<std::byte> bytes, vk::DeviceSize offset = 0) const;
  // The bytes at each (offset, size) region, concatenated: a gather of scattered elements.
  struct Region {
    vk::DeviceSize offset, size;
  };
  std::vector<std::byte> download_regions(const Buffer& buffer, std::span<const Region> regions) const;
  void fill(const Buffer& buffer, std::uint32_t value) const;
  // A discrete GPU: gpu.memory=auto puts the large buffers in device memory there.
  bool discrete() const { return discrete_; }

  template <typename T>
  void upload(const Buffer& buffer, std::span<const T> values, vk::DeviceSize offset = 0) const {
    upload(buffer, std::as_bytes(values), offset);
  }
  template <typename T>
  std::vector<T> download(const Buffer& buffer) const {
    std::vector<T> out(buffer.size / sizeof(T));
    download(buffer, std::as_writable_bytes(std::span<T>(out)));
    return out;
  }
  vk::raii::ShaderModule create_shader(std::span<const std::uint32_t> spirv) const;
  // Every pipeline is created through this cache, which lives as long as the context: the
  // daemon's later bakes on it, and with ContextOptions::pipeline_cache later processes, find
  // their pipelines compiled (a discrete GPU's compiler takes far longer than lavapipe's).
  const vk::raii::PipelineCache& pipeline_cache() const { return pipeline_cache_; }
  // The cache's contents now, for the owner to keep (Baker writes them to its file).
  std::vector<std::byte> pipeline_cache_data() const;
  // How the cache started: "empty", "N bytes given", or why given data was ignored.
  const std::string& pipeline_cache_origin() const { return pipeline_cache_origin_; }

  // The objects every bake on this context makes alike (descriptor set layouts, pipeline
  // layouts, pipelines, a render pass), made once and kept as long as the context, so a later
  // bake makes none. Not only for the compile time: lavapipe keeps part of what each pipeline's
  // creation allocates after the pipeline is gone, and a daemon creating a bake's pipelines
  // anew for every job grew by several MiB under load (docs/reliability.md "Load").
  // `key` must name everything that goes into the object (kept_key() for SPIR-V); the first
  // call with a key makes it by `make`, later ones return the same handle.
  template <typename Raii>
  auto kept(const std::string& key, const std::function<Raii()>& make) const {
    using Handle = std::remove_cvref_t<decltype(*std::declval<const Raii&>())>;
    std::lock_guard lock(kept_mutex_);
    std::unique_ptr<KeptObject>& slot = kept_[std::string(typeid(Raii).name()) + "|" + key];
    if (!slot) {
      slot = std::make_unique<Kept<Raii>>(make());
      ++kept_made_;
    }
    return Handle(*static_cast<const Kept<Raii>&>(*slot).object);
  }
  // How many objects kept() has made (each call of a `make`).
  std::size_t kept_made() const {
    std::lock_guard lock(kept_mutex_);
    return kept_made_;
  }
  // Records commands into a command buffer, submits them and waits for the fence. One
  // submission at a time per context (a context serves one bake at a time).
  void submit_and_wait(const std::function<void(const vk::raii::CommandBuffer&)>& record) const;

  // Validation-layer messages (warnings and errors) since creation.
  std::vector<std::string> validation_messages() const;
  // Whether command buffers can carry debug labels (VK_EXT_debug_utils, enabled with validation).
  bool labels() const { return labels_; }

 private:
  static VkBool32 VKAPI_PTR on_message(VkDebugUtilsMessageSeverityFlagBitsEXT, VkDebugUtilsMessageTypeFlagsEXT,
                                       const VkDebugUtilsMessengerCallbackDataEXT*, void*);

  vk::raii::Context loader_;
  vk::raii::Instance instance_ = nullptr;
  vk::raii::DebugUtilsMessengerEXT messenger_ = nullptr;
  vk::raii::PhysicalDevice physical_ = nullptr;
  vk::raii::Device device_ = nullptr;
  vk::raii::Queue queue_ = nullptr;
  vk::raii::CommandPool pool_ = nullptr;
  vk::raii::CommandBuffer command_ = nullptr;
  vk::raii::Fence fence_ = nullptr;
  vk::raii::PipelineCache pipeline_cache_ = nullptr;
  std::string pipeline_cache_origin_;
  struct KeptObject {
    virtual ~KeptObject() = default;
  };
  template <typename Raii>
  struct Kept : KeptObject {
    explicit Kept(Raii made) : object(std::move(made)) {}
    Raii object;
  };
  mutable std::mutex kept_mutex_;
  mutable std::map<std::string, std::unique_ptr<KeptObject>> kept_;  // destroyed before the device
  mutable std::size_t kept_made_ = 0;
  mutable std::mutex submit_mutex_;
  std::uint32_t queue_family_ = 0;
  double timestamp_period_ns_ = 0;
  std::uint32_t max_texel_buffer_elements_ = 0;
  std::uint32_t subgroup_size_ = 0;
  bool discrete_ = false;
  bool labels_ = false;
  std::string device_name_;
  mutable std::mutex messages_mutex_;
  std::vector<std::string> messages_;
};

}  // namespace radbake::gpu
