// Small helpers for descriptor sets: a pass names its shader stages, and its layout (each
// binding's type, stages and whether the shader reads or writes it) is reflected from their
// SPIR-V, so a binding is declared once, in the GLSL. The C++ writes its buffers by the
// binding constants the build generates from the same SPIR-V (shaders/CMakeLists.txt):
//     set_.write_buffer(receivers_comp_binding::ShotFactor, shot_factor_);
// and the set knows what it holds, so that the orchestrator can place the barriers between passes
// (pass_sequence.h) from what each one reads and writes.
#pragma once

#include <initializer_list>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "context.h"

namespace radbake::gpu {

// One shader stage of a pass: its stage and embedded SPIR-V.
struct ShaderStage {
  vk::ShaderStageFlagBits stage;
  std::span<const std::uint32_t> spirv;
};

// One buffer a pass touches, as a barrier needs it: at which stages, reading, writing or both.
struct BufferUse {
  const Buffer* buffer = nullptr;
  std::string name;  // the GLSL block's name (ShotFactor), for messages and dumps
  vk::PipelineStageFlags stages;
  vk::AccessFlags reads, writes;  // empty where it does not
};

// One descriptor set with its own pool; its layout is kept by the context (Context::kept). A
// binding the stages declare alike is one binding seen by all of them; declared with different
// types it is an error. A binding left unwritten makes set() throw, naming the pass and the
// binding.
class DescriptorSet {
 public:
  DescriptorSet(const Context& context, std::string pass_name, std::initializer_list<ShaderStage> stages);

  vk::DescriptorSetLayout layout() const { return layout_; }  // kept by the context
  vk::DescriptorSet set() const;

  // A buffer, or for a storage texel buffer (`layout(rgba32f) uniform imageBuffer`) a view of the
  // buffer as texels of the format the shader declares, which the set keeps. On lavapipe a
  // texel's load costs a few times less than a storage buffer's (docs/performance.md, 2026-12-25).
  void write_buffer(std::uint32_t binding, const Buffer& buffer) const;

  // The buffers bound, with how the shaders use them.
  std::vector<BufferUse> buffer_uses() const;

 private:
  struct Binding {
    vk::DescriptorType type;
    vk::ShaderStageFlags stages;
    std::string name;
    vk::Format format = vk::Format::eUndefined;  // a storage texel buffer's
    bool reads = true, writes = false;
    const Buffer* buffer = nullptr;
    vk::raii::BufferView view = nullptr;  // a storage texel buffer's view of `buffer`
    bool written = false;
  };
  Binding& buffer_binding(std::uint32_t binding) const;  // marks it written

  const Context& context_;
  std::string pass_name_;
  mutable std::map<std::uint32_t, Binding> bindings_;
  vk::DescriptorSetLayout layout_;
  vk::raii::DescriptorPool pool_ = nullptr;
  vk::raii::DescriptorSet set_ = nullptr;
};

// A pipeline layout of one set and one push-constant range of `push_size` bytes, kept by the
// context (Context::kept): the same set layout and range give the same handle in every bake.
vk::PipelineLayout make_pipeline_layout(const Context& context, const DescriptorSet& set, vk::ShaderStageFlags push_stages,
                                        std::uint32_t push_size);

// What a specialization sets, as part of a key for Context::kept: its entries and its bytes.
std::string specialization_key(const vk::SpecializationInfo* specialization);

// A compute pipeline from embedded SPIR-V; `specialization` sets its constant_id values. Kept by
// the context, so only a context's first bake compiles it.
vk::Pipeline make_compute_pipeline(const Context& context, vk::PipelineLayout layout, std::span<const std::uint32_t> spirv,
                                   const vk::SpecializationInfo* specialization = nullptr);

}  // namespace radbake::gpu
