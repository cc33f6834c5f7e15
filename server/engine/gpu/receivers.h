// The receiver pass (shaders/receivers.comp.glsl): every texel element gathers the form factors
// (or Lambert's law) of the batch's shooters, tests itself against each shooter's visibility map,
// and adds the light to its irradiance, radiosity and unshot radiosity.
#pragma once

#include "context.h"
#include "descriptors.h"
#include "visibility.h"

namespace radbake::gpu {

struct ReceiverPush;

// The texel elements on the GPU: a vec4 per element in every buffer but `triangle` and `area`.
struct ElementBuffers {
  Buffer position_area;  // xyz, area (m^2)
  Buffer normal_sided;   // xyz, 1 if the material is two-sided
  Buffer reflectance;    // rgb
  Buffer triangle;       // uint: the scene triangle with the texel's largest piece
  Buffer triangle_width; // float per scene triangle: its smallest altitude, for culling
  Buffer area;           // float, for the selection pass
  Buffer irradiance, irradiance_compensation;  // rgb H and its Kahan compensation
  Buffer radiosity, radiosity_compensation;    // rgb B and its Kahan compensation
  Buffer unshot;                               // rgb U
};

class ReceiverPass {
 public:
  ReceiverPass(const Context& context, const Buffer& shooters, const ElementBuffers& elements, std::uint32_t element_count,
               const VisibilityPass& visibility);

  // Records the dispatch and a barrier making its writes visible to the selection pass and the host.
  void record(const vk::raii::CommandBuffer& cmd, const ReceiverPush& push) const;

  // After the submission: the power the batch delivered to all receivers, W.
  double delivered_power() const;

 private:
  std::uint32_t groups_;
  DescriptorSet set_;
  vk::raii::PipelineLayout pipeline_layout_ = nullptr;
  vk::raii::Pipeline pipeline_ = nullptr;
  Buffer group_delivered_;
};

}  // namespace radbake::gpu
