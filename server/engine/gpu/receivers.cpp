#include "receivers.h"

#include "gpu_shared.h"
#include "shaders/receivers.comp.h"

namespace radbake::gpu {

ReceiverPass::ReceiverPass(const Context& context, const Buffer& shooters, const ElementBuffers& elements,
                           std::uint32_t element_count, const VisibilityPass& visibility)
    : groups_((element_count + RECEIVER_GROUP_SIZE - 1) / RECEIVER_GROUP_SIZE),
      set_(context, {Binding{}, Binding{}, Binding{}, Binding{}, Binding{}, Binding{}, Binding{}, Binding{}, Binding{}, Binding{},
                     Binding{}, Binding{}, Binding{.type = vk::DescriptorType::eCombinedImageSampler},
                     Binding{}, Binding{}}) {
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(ReceiverPush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, receivers_comp_spv);
  group_delivered_ = context.create_buffer(std::max<std::uint32_t>(groups_, 1) * sizeof(float));
  const std::array<const Buffer*, 12> buffers = {&shooters,
                                                 &elements.position_area,
                                                 &elements.normal_sided,
                                                 &elements.reflectance,
                                                 &elements.triangle,
                                                 &visibility.visible_mask(),
                                                 &elements.irradiance,
                                                 &elements.irradiance_compensation,
                                                 &elements.radiosity,
                                                 &elements.radiosity_compensation,
                                                 &elements.unshot,
                                                 &group_delivered_};
  for (std::uint32_t b = 0; b < buffers.size(); ++b) set_.write_buffer(b, *buffers[b]);
  set_.write_image(12, visibility.id_view(), visibility.sampler(), vk::ImageLayout::eShaderReadOnlyOptimal);
  set_.write_buffer(13, visibility.planes());
  set_.write_buffer(14, elements.triangle_width);
}

void ReceiverPass::record(const vk::raii::CommandBuffer& cmd, const ReceiverPush& push) const {
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, *pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, *pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<ReceiverPush>(*pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch(groups_, 1, 1);
  const vk::MemoryBarrier done{.srcAccessMask = vk::AccessFlagBits::eShaderWrite,
                               .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eHostRead};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader,
                      vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eHost, {}, done, nullptr, nullptr);
}

double ReceiverPass::delivered_power() const {
  double sum = 0;
  for (float g : group_delivered_.as<const float>().first(groups_)) sum += g;
  return sum;
}

}  // namespace radbake::gpu
