// The visibility pass (shaders/visibility.{vert,frag}.glsl): for each shooter of a batch, the
// scene rendered through the stereographic projection of the shooter's hemisphere into one layer
// of a triangle-id + depth array image, and the shooter's bit set in a visible-triangle mask.
#pragma once

#include <span>
#include <vector>

#include "context.h"
#include "descriptors.h"

namespace radbake::gpu {

struct VisibilityVertex {
  float x, y, z;          // world space
  std::uint32_t triangle;  // the scene triangle this piece came from
};

class VisibilityPass {
 public:
  // `shooters` holds up to `layers` Shooter structs; `planes` one vec4 (unit normal, n . p) per
  // scene triangle, which also sizes the mask. `vertices` is a triangle list; each triangle is
  // cut, per shooter, until no edge segment subtends more than `max_edge_angle` radians.
  VisibilityPass(const Context& context, std::span<const VisibilityVertex> vertices, std::span<const float> planes,
                 std::uint32_t resolution, std::uint32_t layers, const Buffer& shooters, float max_edge_angle);

  // Clears the mask and renders shooters 0 .. shooter_count-1, then makes the maps and the mask
  // visible to compute shaders.
  void record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count) const;

  const Buffer& visible_mask() const { return visible_mask_; }
  const Buffer& planes() const { return planes_; }
  vk::ImageView id_view() const { return *id_array_view_; }
  vk::Sampler sampler() const { return *sampler_; }
  std::uint32_t resolution() const { return resolution_; }
  std::uint32_t vertex_count() const { return vertex_count_; }

  static constexpr vk::Format kDepthFormat = vk::Format::eD32Sfloat;
  static constexpr vk::Format kIdFormat = vk::Format::eR32Uint;
  // Every stage reads the shooter (binding 0) and the push constants.
  static constexpr vk::ShaderStageFlags kPushStages = vk::ShaderStageFlagBits::eVertex | vk::ShaderStageFlagBits::eTessellationControl |
                                                      vk::ShaderStageFlagBits::eTessellationEvaluation |
                                                      vk::ShaderStageFlagBits::eFragment;

 private:
  std::uint32_t resolution_, layers_;
  float max_edge_angle_;
  std::uint32_t vertex_count_;
  DescriptorSet set_;
  Buffer vertices_, planes_, visible_mask_;
  Context::Image depth_, id_;
  vk::raii::ImageView id_array_view_ = nullptr;
  std::vector<vk::raii::ImageView> layer_views_;
  std::vector<vk::raii::Framebuffer> framebuffers_;
  vk::raii::RenderPass render_pass_ = nullptr;
  vk::raii::PipelineLayout pipeline_layout_ = nullptr;
  vk::raii::Pipeline pipeline_ = nullptr;
  vk::raii::Sampler sampler_ = nullptr;
};

}  // namespace radbake::gpu
