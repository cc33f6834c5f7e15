#include "visibility.h"

#include <algorithm>
#include <cstring>
#include <limits>

#include "gpu_shared.h"
#include "shaders/visibility.frag.h"
#include "shaders/visibility.tesc.h"
#include "shaders/visibility.tese.h"
#include "shaders/visibility.vert.h"

namespace radbake::gpu {
namespace {

vk::raii::ImageView make_view(const Context& context, vk::Image image, vk::Format format, vk::ImageAspectFlags aspect,
                              vk::ImageViewType type, std::uint32_t first_layer, std::uint32_t layer_count) {
  return vk::raii::ImageView(context.device(),
                             vk::ImageViewCreateInfo{.image = image,
                                                     .viewType = type,
                                                     .format = format,
                                                     .subresourceRange = {.aspectMask = aspect,
                                                                          .baseMipLevel = 0,
                                                                          .levelCount = 1,
                                                                          .baseArrayLayer = first_layer,
                                                                          .layerCount = layer_count}});
}

}  // namespace

VisibilityPass::VisibilityPass(const Context& context, std::span<const VisibilityVertex> vertices, std::span<const float> planes,
                               std::uint32_t resolution, std::uint32_t layers, const Buffer& shooters, float max_edge_angle)
    : resolution_(resolution),
      layers_(layers),
      max_edge_angle_(max_edge_angle),
      vertex_count_(static_cast<std::uint32_t>(vertices.size())),
      set_(context, "visibility",
           {{vk::ShaderStageFlagBits::eVertex, visibility_vert_spv},
            {vk::ShaderStageFlagBits::eTessellationControl, visibility_tesc_spv},
            {vk::ShaderStageFlagBits::eTessellationEvaluation, visibility_tese_spv},
            {vk::ShaderStageFlagBits::eFragment, visibility_frag_spv}}) {
  if (layers == 0 || layers > GPU_MAX_BATCH) throw VulkanError("visibility: batch must be 1 to 32 shooters");
  const auto& device = context.device();
  vertices_ = context.create_buffer(std::max<std::size_t>(vertices.size_bytes(), 16), vk::BufferUsageFlagBits::eVertexBuffer);
  if (!vertices.empty()) std::memcpy(vertices_.mapped, vertices.data(), vertices.size_bytes());
  const std::size_t triangle_count = planes.size() / 4;
  planes_ = context.create_buffer(std::max<std::size_t>(planes.size_bytes(), 16));
  if (!planes.empty()) std::memcpy(planes_.mapped, planes.data(), planes.size_bytes());
  visible_mask_ = context.create_buffer(std::max<std::size_t>(triangle_count, 1) * sizeof(std::uint32_t),
                                        vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eTransferDst);
  set_.write_buffer(0, shooters);
  set_.write_buffer(1, visible_mask_);
  set_.write_buffer(2, planes_);

  // Depth only orders the fragments; the receivers read the id map (and the triangles' planes).
  depth_ = context.create_image(kDepthFormat, resolution, resolution, layers, vk::ImageUsageFlagBits::eDepthStencilAttachment);
  id_ = context.create_image(kIdFormat, resolution, resolution, layers,
                             vk::ImageUsageFlagBits::eColorAttachment | vk::ImageUsageFlagBits::eSampled);
  id_array_view_ = make_view(context, *id_.image, kIdFormat, vk::ImageAspectFlagBits::eColor, vk::ImageViewType::e2DArray, 0, layers);

  // The id attachment is cleared, written, and left ready for the receivers' texelFetch; depth is
  // cleared and thrown away.
  const std::array<vk::AttachmentDescription, 2> attachments = {
      vk::AttachmentDescription{.format = kIdFormat, .samples = vk::SampleCountFlagBits::e1,
                                .loadOp = vk::AttachmentLoadOp::eClear, .storeOp = vk::AttachmentStoreOp::eStore,
                                .stencilLoadOp = vk::AttachmentLoadOp::eDontCare, .stencilStoreOp = vk::AttachmentStoreOp::eDontCare,
                                .initialLayout = vk::ImageLayout::eUndefined, .finalLayout = vk::ImageLayout::eShaderReadOnlyOptimal},
      vk::AttachmentDescription{.format = kDepthFormat, .samples = vk::SampleCountFlagBits::e1,
                                .loadOp = vk::AttachmentLoadOp::eClear, .storeOp = vk::AttachmentStoreOp::eDontCare,
                                .stencilLoadOp = vk::AttachmentLoadOp::eDontCare, .stencilStoreOp = vk::AttachmentStoreOp::eDontCare,
                                .initialLayout = vk::ImageLayout::eUndefined,
                                .finalLayout = vk::ImageLayout::eDepthStencilAttachmentOptimal}};
  const vk::AttachmentReference id_ref{.attachment = 0, .layout = vk::ImageLayout::eColorAttachmentOptimal};
  const vk::AttachmentReference depth_ref{.attachment = 1, .layout = vk::ImageLayout::eDepthStencilAttachmentOptimal};
  const vk::SubpassDescription subpass{.pipelineBindPoint = vk::PipelineBindPoint::eGraphics, .colorAttachmentCount = 1,
                                       .pColorAttachments = &id_ref, .pDepthStencilAttachment = &depth_ref};
  const auto attachment_stages = vk::PipelineStageFlagBits::eEarlyFragmentTests | vk::PipelineStageFlagBits::eLateFragmentTests |
                                 vk::PipelineStageFlagBits::eColorAttachmentOutput;
  const auto attachment_writes = vk::AccessFlagBits::eDepthStencilAttachmentWrite | vk::AccessFlagBits::eDepthStencilAttachmentRead |
                                 vk::AccessFlagBits::eColorAttachmentWrite;
  const std::array<vk::SubpassDependency, 2> dependencies = {
      // The previous batch's receivers read these layers, and its depth writes must land first.
      vk::SubpassDependency{.srcSubpass = VK_SUBPASS_EXTERNAL, .dstSubpass = 0,
                            .srcStageMask = vk::PipelineStageFlagBits::eComputeShader | attachment_stages,
                            .dstStageMask = attachment_stages,
                            .srcAccessMask = vk::AccessFlagBits::eDepthStencilAttachmentWrite, .dstAccessMask = attachment_writes},
      vk::SubpassDependency{.srcSubpass = 0, .dstSubpass = VK_SUBPASS_EXTERNAL,
                            .srcStageMask = attachment_stages, .dstStageMask = vk::PipelineStageFlagBits::eComputeShader,
                            .srcAccessMask = attachment_writes, .dstAccessMask = vk::AccessFlagBits::eShaderRead}};
  render_pass_ = vk::raii::RenderPass(device, vk::RenderPassCreateInfo{.attachmentCount = attachments.size(),
                                                                       .pAttachments = attachments.data(),
                                                                       .subpassCount = 1,
                                                                       .pSubpasses = &subpass,
                                                                       .dependencyCount = dependencies.size(),
                                                                       .pDependencies = dependencies.data()});
  for (std::uint32_t layer = 0; layer < layers; ++layer) {
    layer_views_.push_back(make_view(context, *id_.image, kIdFormat, vk::ImageAspectFlagBits::eColor, vk::ImageViewType::e2D, layer, 1));
    layer_views_.push_back(make_view(context, *depth_.image, kDepthFormat, vk::ImageAspectFlagBits::eDepth, vk::ImageViewType::e2D, layer, 1));
    const std::array<vk::ImageView, 2> views = {*layer_views_[2 * layer], *layer_views_[2 * layer + 1]};
    framebuffers_.emplace_back(device, vk::FramebufferCreateInfo{.renderPass = *render_pass_, .attachmentCount = views.size(),
                                                                 .pAttachments = views.data(), .width = resolution,
                                                                 .height = resolution, .layers = 1});
  }

  pipeline_layout_ = make_pipeline_layout(context, set_, kPushStages, sizeof(VisibilityPush));
  const vk::raii::ShaderModule vertex_shader = context.create_shader(visibility_vert_spv);
  const vk::raii::ShaderModule control_shader = context.create_shader(visibility_tesc_spv);
  const vk::raii::ShaderModule evaluation_shader = context.create_shader(visibility_tese_spv);
  const vk::raii::ShaderModule fragment_shader = context.create_shader(visibility_frag_spv);
  const std::array<vk::PipelineShaderStageCreateInfo, 4> stages = {
      vk::PipelineShaderStageCreateInfo{.stage = vk::ShaderStageFlagBits::eVertex, .module = *vertex_shader, .pName = "main"},
      vk::PipelineShaderStageCreateInfo{.stage = vk::ShaderStageFlagBits::eTessellationControl, .module = *control_shader, .pName = "main"},
      vk::PipelineShaderStageCreateInfo{.stage = vk::ShaderStageFlagBits::eTessellationEvaluation, .module = *evaluation_shader,
                                        .pName = "main"},
      vk::PipelineShaderStageCreateInfo{.stage = vk::ShaderStageFlagBits::eFragment, .module = *fragment_shader, .pName = "main"}};
  const vk::VertexInputBindingDescription binding{.binding = 0, .stride = sizeof(VisibilityVertex), .inputRate = vk::VertexInputRate::eVertex};
  const std::array<vk::VertexInputAttributeDescription, 2> attributes = {
      vk::VertexInputAttributeDescription{.location = 0, .binding = 0, .format = vk::Format::eR32G32B32Sfloat, .offset = 0},
      vk::VertexInputAttributeDescription{.location = 1, .binding = 0, .format = vk::Format::eR32Uint,
                                          .offset = offsetof(VisibilityVertex, triangle)}};
  const vk::PipelineVertexInputStateCreateInfo vertex_input{.vertexBindingDescriptionCount = 1, .pVertexBindingDescriptions = &binding,
                                                            .vertexAttributeDescriptionCount = attributes.size(),
                                                            .pVertexAttributeDescriptions = attributes.data()};
  // Each scene triangle is one 3-point patch, cut per shooter by visibility.tesc.glsl.
  const vk::PipelineInputAssemblyStateCreateInfo assembly{.topology = vk::PrimitiveTopology::ePatchList};
  const vk::PipelineTessellationStateCreateInfo tessellation{.patchControlPoints = 3};
  const vk::Viewport viewport{.x = 0, .y = 0, .width = float(resolution), .height = float(resolution), .minDepth = 0, .maxDepth = 1};
  const vk::Rect2D scissor{.offset = {0, 0}, .extent = {resolution, resolution}};
  const vk::PipelineViewportStateCreateInfo viewport_state{.viewportCount = 1, .pViewports = &viewport, .scissorCount = 1,
                                                           .pScissors = &scissor};
  // No culling: a one-sided surface still blocks light from behind (as in the reference).
  const vk::PipelineRasterizationStateCreateInfo raster{.polygonMode = vk::PolygonMode::eFill, .cullMode = vk::CullModeFlagBits::eNone,
                                                        .frontFace = vk::FrontFace::eCounterClockwise, .lineWidth = 1.0f};
  const vk::PipelineMultisampleStateCreateInfo multisample{.rasterizationSamples = vk::SampleCountFlagBits::e1};
  const vk::PipelineDepthStencilStateCreateInfo depth_state{.depthTestEnable = VK_TRUE, .depthWriteEnable = VK_TRUE,
                                                            .depthCompareOp = vk::CompareOp::eLess};
  const vk::PipelineColorBlendAttachmentState blend_attachment{.blendEnable = VK_FALSE, .colorWriteMask = vk::ColorComponentFlagBits::eR};
  const vk::PipelineColorBlendStateCreateInfo blend{.attachmentCount = 1, .pAttachments = &blend_attachment};
  pipeline_ = vk::raii::Pipeline(device, nullptr,
                                 vk::GraphicsPipelineCreateInfo{.stageCount = stages.size(), .pStages = stages.data(),
                                                                .pVertexInputState = &vertex_input, .pInputAssemblyState = &assembly,
                                                                .pTessellationState = &tessellation,
                                                                .pViewportState = &viewport_state, .pRasterizationState = &raster,
                                                                .pMultisampleState = &multisample, .pDepthStencilState = &depth_state,
                                                                .pColorBlendState = &blend, .layout = *pipeline_layout_,
                                                                .renderPass = *render_pass_, .subpass = 0});
  sampler_ = vk::raii::Sampler(device, vk::SamplerCreateInfo{.magFilter = vk::Filter::eNearest, .minFilter = vk::Filter::eNearest,
                                                             .mipmapMode = vk::SamplerMipmapMode::eNearest,
                                                             .addressModeU = vk::SamplerAddressMode::eClampToEdge,
                                                             .addressModeV = vk::SamplerAddressMode::eClampToEdge,
                                                             .addressModeW = vk::SamplerAddressMode::eClampToEdge,
                                                             .maxLod = 0});

  // Every layer starts in the layout the receivers read, so a batch with fewer shooters than
  // layers never samples an image in an undefined layout.
  context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    const std::array<vk::ImageMemoryBarrier, 1> barriers = {
        vk::ImageMemoryBarrier{.srcAccessMask = {}, .dstAccessMask = vk::AccessFlagBits::eShaderRead,
                               .oldLayout = vk::ImageLayout::eUndefined, .newLayout = vk::ImageLayout::eShaderReadOnlyOptimal,
                               .srcQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED, .dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED,
                               .image = *id_.image,
                               .subresourceRange = {vk::ImageAspectFlagBits::eColor, 0, 1, 0, layers}}};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTopOfPipe, vk::PipelineStageFlagBits::eComputeShader, {}, nullptr, nullptr,
                        barriers);
  });
}

// Under AddressSanitizer one lavapipe draw with tessellation costs the square of its triangle
// count (measured: ManyEmitters' 2080 triangles, 600+ s as one draw, 17 s in draws of 128): the
// tessellation stage appears to grow its output buffer patch by patch, and ASan's realloc always
// copies where glibc's remaps. Sanitized builds therefore draw in chunks; other builds draw once,
// since each extra draw costs lavapipe about 20 us (the same test, 3.3 s against 3.8 s).
#if defined(__SANITIZE_ADDRESS__)
constexpr std::uint32_t kVerticesPerDraw = 3 * 128;
#else
constexpr std::uint32_t kVerticesPerDraw = std::numeric_limits<std::uint32_t>::max();
#endif

void VisibilityPass::record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count) const {
  // The previous batch's receivers read the mask: clear it only after they are done.
  const vk::MemoryBarrier before_clear{.srcAccessMask = vk::AccessFlagBits::eShaderRead, .dstAccessMask = vk::AccessFlagBits::eTransferWrite};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, vk::PipelineStageFlagBits::eTransfer, {}, before_clear, nullptr, nullptr);
  cmd.fillBuffer(*visible_mask_.buffer, 0, VK_WHOLE_SIZE, 0);
  const vk::MemoryBarrier after_clear{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                      .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eFragmentShader, {}, after_clear, nullptr, nullptr);

  const std::array<vk::ClearValue, 2> clears = {vk::ClearValue{.color = {.uint32 = std::array<std::uint32_t, 4>{0xffffffffu, 0, 0, 0}}},
                                                vk::ClearValue{.depthStencil = {.depth = 1.0f, .stencil = 0}}};
  const vk::DeviceSize offset = 0;
  for (std::uint32_t slot = 0; slot < shooter_count && slot < layers_; ++slot) {
    cmd.beginRenderPass(vk::RenderPassBeginInfo{.renderPass = *render_pass_, .framebuffer = *framebuffers_[slot],
                                                .renderArea = {.offset = {0, 0}, .extent = {resolution_, resolution_}},
                                                .clearValueCount = clears.size(), .pClearValues = clears.data()},
                        vk::SubpassContents::eInline);
    cmd.bindPipeline(vk::PipelineBindPoint::eGraphics, *pipeline_);
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eGraphics, *pipeline_layout_, 0, set_.set(), nullptr);
    const VisibilityPush push{.slot = slot, .map_resolution = resolution_, .max_edge_angle = max_edge_angle_, .pad0 = 0};
    cmd.pushConstants<VisibilityPush>(*pipeline_layout_, kPushStages, 0, push);
    cmd.bindVertexBuffers(0, *vertices_.buffer, offset);
    for (std::uint32_t first = 0; first < vertex_count_; first += kVerticesPerDraw)
      cmd.draw(std::min(kVerticesPerDraw, vertex_count_ - first), 1, first, 0);
    cmd.endRenderPass();
  }
  // The fragment shader's mask writes, for the receivers.
  const vk::MemoryBarrier mask_ready{.srcAccessMask = vk::AccessFlagBits::eShaderWrite, .dstAccessMask = vk::AccessFlagBits::eShaderRead};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eFragmentShader, vk::PipelineStageFlagBits::eComputeShader, {}, mask_ready, nullptr,
                      nullptr);
}

}  // namespace radbake::gpu
