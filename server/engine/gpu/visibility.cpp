#include "visibility.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>

#include "gpu_shared.h"
#include "shaders/visibility.frag.h"
#include "shaders/visibility_cast.comp.h"
#include "shaders/visibility.tesc.h"
#include "shaders/visibility.tese.h"
#include "shaders/visibility.vert.h"
#include "shaders/visibility_raster.comp.h"
#include "shaders/visibility_scan.comp.h"
#include "shaders/visibility_sort.comp.h"
#include "shaders/visibility_whole.vert.h"

namespace radbake::gpu {
namespace {

// Under AddressSanitizer one lavapipe draw with tessellation costs the square of its triangle
// count (measured: ManyEmitters' 2080 triangles, 600+ s as one draw, 17 s in draws of 128): the
// tessellation stage appears to grow its output buffer patch by patch, and ASan's realloc always
// copies where glibc's remaps. Sanitized builds therefore split each list into draws of 128
// pieces; other builds draw each list at once, since each extra draw costs lavapipe about 20 us
// (the same test, 3.3 s against 3.8 s).
#if defined(__SANITIZE_ADDRESS__)
constexpr std::uint32_t kPiecesPerDraw = 128;
#else
constexpr std::uint32_t kPiecesPerDraw = std::numeric_limits<std::uint32_t>::max();
#endif


static_assert(CAST_BLOCK == 4, "visibility_cast.comp.glsl's cast_block tests a block's 16 pixels, two per lane of a subgroup of 8 or more");

// How the cast pass covers the boxes of `resolution`-sided maps (VisibilityPass::CastPlan).
VisibilityPass::CastPlan plan_cast(const Context& context, std::uint32_t resolution, CastBlocks choice) {
  VisibilityPass::CastPlan plan;
  const std::uint64_t pixels = std::uint64_t{resolution} * resolution;
  plan.pixels_per_step = pixels <= std::uint64_t{CAST_STEPS_PER_PIECE} * 2 * SORT_CLUSTER_PIECES ? 2 : 8;
  // By blocks, per run of its subgroup's blocks an invocation runs one iteration to test its
  // block and one per kept block of the run: at most 1 + subgroup size. So a chunk of
  // CAST_STEPS_PER_PIECE / (1 + that) runs keeps a piece within CAST_STEPS_PER_PIECE iterations
  // per invocation (lavapipe: 6336 blocks, a 318^2 map's box).
  plan.chunk_blocks = CAST_STEPS_PER_PIECE / (1 + context.subgroup_size()) * SORT_CLUSTER_PIECES;
  // A kept block's 16 pixels are two per lane of a subgroup.
  const bool blocks_possible = context.subgroup_size() >= 8;
  if (choice == CastBlocks::always && !blocks_possible)
    throw VulkanError(context.device_name() + ": the cast pass's blocks need subgroups of at least 8 invocations");
  plan.blocks = choice == CastBlocks::always || (choice == CastBlocks::automatic && blocks_possible);
  return plan;
}

}  // namespace

VisibilityPass::VisibilityPass(const Context& context, std::span<const VisibilityVertex> vertices, std::span<const float> planes,
                               std::uint32_t resolution, std::uint32_t layers, const Buffer& shooters, float max_edge_angle,
                               Memory memory, float small_pixels, bool cast_cut, CastBlocks cast_blocks)
    : resolution_(resolution),
      layers_(layers),
      max_edge_angle_(max_edge_angle),
      small_pixels_(small_pixels),
      cast_cut_(cast_cut),
      cast_(plan_cast(context, resolution, cast_blocks)),
      piece_count_(static_cast<std::uint32_t>(vertices.size() / 3)),
      cluster_count_((piece_count_ + SORT_CLUSTER_PIECES - 1) / SORT_CLUSTER_PIECES),
      sort_groups_(std::max<std::uint32_t>((cluster_count_ + VISIBILITY_SORT_GROUP_SIZE - 1) / VISIBILITY_SORT_GROUP_SIZE, 1)),
      pieces_per_draw_(std::clamp<std::uint32_t>(piece_count_, 1, kPiecesPerDraw)),
      draws_per_list_(std::max<std::uint32_t>((piece_count_ + pieces_per_draw_ - 1) / pieces_per_draw_, 1)),
      set_(context, "visibility",
           {{vk::ShaderStageFlagBits::eVertex, visibility_vert_spv},
            {vk::ShaderStageFlagBits::eVertex, visibility_whole_vert_spv},
            {vk::ShaderStageFlagBits::eTessellationControl, visibility_tesc_spv},
            {vk::ShaderStageFlagBits::eTessellationEvaluation, visibility_tese_spv},
            {vk::ShaderStageFlagBits::eFragment, visibility_frag_spv}}),
      sort_set_(context, "visibility sort",
                {{vk::ShaderStageFlagBits::eCompute, visibility_sort_comp_spv},
                 {vk::ShaderStageFlagBits::eCompute, visibility_scan_comp_spv},
                 {vk::ShaderStageFlagBits::eCompute, visibility_raster_comp_spv},
                 {vk::ShaderStageFlagBits::eCompute, visibility_cast_comp_spv}}) {
  if (layers == 0 || layers > GPU_MAX_BATCH) throw VulkanError("visibility: batch must be 1 to 32 shooters");
  const auto& device = context.device();
  const auto storage = vk::BufferUsageFlagBits::eStorageBuffer;
  corners_ = context.create_buffer(std::max<std::size_t>(vertices.size_bytes(), 16), storage, memory);
  context.upload(corners_, vertices);
  const std::size_t triangle_count = planes.size() / 4;
  planes_ = context.create_buffer(std::max<std::size_t>(planes.size_bytes(), 16), storage, memory);
  context.upload(planes_, planes);
  visible_mask_ = context.create_buffer(std::max<std::size_t>(triangle_count, 1) * sizeof(std::uint32_t),
                                        storage | vk::BufferUsageFlagBits::eTransferDst, memory);
  // Per layer: a list as long as the mesh, the sort's workgroup counts and offsets, and two lists'
  // indirect draws.
  drawn_pieces_ = context.create_buffer(std::size_t{layers} * std::max<std::uint32_t>(piece_count_, 1) * sizeof(std::uint32_t), storage, memory);
  group_counts_ = context.create_buffer(std::size_t{layers} * sort_groups_ * 2 * sizeof(std::uint32_t), storage, memory);
  group_offsets_ = context.create_buffer(std::size_t{layers} * sort_groups_ * 2 * sizeof(std::uint32_t), storage, memory);
  draws_ = context.create_buffer(std::size_t{layers} * 2 * draws_per_list_ * sizeof(vk::DrawIndirectCommand),
                                 storage | vk::BufferUsageFlagBits::eIndirectBuffer, memory);
  // Per layer: each cluster's pieces by class (the sort's: a bit each, three classes), and the
  // map: 64-bit (depth, triangle) values, all ones when empty, which the draws and both compute
  // rasterisers keep the nearest of by atomicMin (visibility_compute_maps.h).
  piece_classes_ = context.create_buffer(std::size_t{layers} * sort_groups_ * VISIBILITY_SORT_GROUP_SIZE * PIECE_CLASS_WORDS * 2 * sizeof(std::uint32_t),
                                         storage, memory);
  id_maps_ = context.create_buffer(std::size_t{layers} * resolution * resolution * sizeof(std::uint64_t),
                                   storage | vk::BufferUsageFlagBits::eTransferDst, memory);
  // Not emptied here: record() empties each map's rows before the batch draws it, and nothing
  // reads a map elsewhere. Emptying all of them at once took 0.59 s of the set-up at
  // quality=production (32 maps of 1024^2, 256 MiB).
  // The dispatch, then at most one entry (a uvec4) per (slot, cluster).
  cast_work_ = context.create_buffer((1 + std::size_t{layers} * std::max<std::uint32_t>(cluster_count_, 1)) * 4 * sizeof(std::uint32_t),
                                     storage | vk::BufferUsageFlagBits::eIndirectBuffer | vk::BufferUsageFlagBits::eTransferDst, memory);
  // The draw's stages share one set: each binding by the stage that declares it.
  set_.write_buffer(visibility_frag_binding::shooters, shooters);
  set_.write_buffer(visibility_frag_binding::VisibleMask, visible_mask_);
  set_.write_buffer(visibility_frag_binding::planes, planes_);
  set_.write_buffer(visibility_vert_binding::corners, corners_);
  set_.write_buffer(visibility_vert_binding::drawn_pieces, drawn_pieces_);
  set_.write_buffer(visibility_frag_binding::IdMaps, id_maps_);
  // Each cluster's bounding sphere (the box's centre, and the farthest corner from it) and its
  // longest edge, for the sort's whole-cluster tests.
  std::vector<float> bounds(std::size_t{std::max<std::uint32_t>(cluster_count_, 1)} * 8);
  for (std::uint32_t c = 0; c < cluster_count_; ++c) {
    const std::size_t first = std::size_t{c} * SORT_CLUSTER_PIECES * 3;
    const auto corners = vertices.subspan(first, std::min<std::size_t>(SORT_CLUSTER_PIECES * 3, vertices.size() - first));
    const auto at = [](const VisibilityVertex& v) { return std::array<float, 3>{v.x, v.y, v.z}; };
    const auto distance = [](const std::array<float, 3>& a, const std::array<float, 3>& b) {
      return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
    };
    std::array<float, 3> low = at(corners[0]), high = low;
    for (const VisibilityVertex& v : corners)
      for (int a = 0; a < 3; ++a) low[a] = std::min(low[a], at(v)[a]), high[a] = std::max(high[a], at(v)[a]);
    const std::array<float, 3> centre = {0.5f * (low[0] + high[0]), 0.5f * (low[1] + high[1]), 0.5f * (low[2] + high[2])};
    float radius = 0, longest = 0;
    for (std::size_t k = 0; k < corners.size(); ++k) {
      radius = std::max(radius, distance(at(corners[k]), centre));
      longest = std::max(longest, distance(at(corners[k]), at(corners[k - k % 3 + (k + 1) % 3])));
    }
    const std::array<float, 8> record = {centre[0], centre[1], centre[2], radius, longest, 0, 0, 0};
    std::copy(record.begin(), record.end(), bounds.begin() + 8 * c);
  }
  cluster_bounds_ = context.create_buffer(bounds.size() * sizeof(float), storage, memory);
  context.upload(cluster_bounds_, std::span<const float>(bounds));
  namespace sort = visibility_sort_comp_binding;
  sort_set_.write_buffer(sort::cluster_bounds, cluster_bounds_);
  sort_set_.write_buffer(sort::shooters, shooters);
  sort_set_.write_buffer(sort::corners, corners_);
  sort_set_.write_buffer(sort::DrawnPieces, drawn_pieces_);
  sort_set_.write_buffer(sort::GroupCounts, group_counts_);
  sort_set_.write_buffer(sort::GroupOffsets, group_offsets_);
  sort_set_.write_buffer(visibility_scan_comp_binding::Draws, draws_);
  sort_set_.write_buffer(sort::PieceClasses, piece_classes_);
  sort_set_.write_buffer(sort::CastWork, cast_work_);
  namespace small = visibility_raster_comp_binding;
  sort_set_.write_buffer(small::IdMaps, id_maps_);
  sort_set_.write_buffer(small::VisibleMask, visible_mask_);
  sort_set_.write_buffer(small::planes, planes_);
  sort_layout_ = make_pipeline_layout(context, sort_set_, vk::ShaderStageFlagBits::eCompute, sizeof(VisibilitySortPush));
  const std::uint32_t write_lists = 1;
  const vk::SpecializationMapEntry write_entry{.constantID = 0, .offset = 0, .size = sizeof(std::uint32_t)};
  const vk::SpecializationInfo write_spec{.mapEntryCount = 1, .pMapEntries = &write_entry, .dataSize = sizeof(write_lists),
                                          .pData = &write_lists};
  sort_count_pipeline_ = make_compute_pipeline(context, sort_layout_, visibility_sort_comp_spv);
  sort_write_pipeline_ = make_compute_pipeline(context, sort_layout_, visibility_sort_comp_spv, &write_spec);
  scan_pipeline_ = make_compute_pipeline(context, sort_layout_, visibility_scan_comp_spv);
  if (small_pixels_ > 0) raster_pipeline_ = make_compute_pipeline(context, sort_layout_, visibility_raster_comp_spv);
  if (cast_cut_) {
    const std::array<std::uint32_t, 3> cast_constants = {cast_.pixels_per_step, cast_.blocks ? 1u : 0u, cast_.chunk_blocks};
    const std::array<vk::SpecializationMapEntry, 3> cast_entries = {
        vk::SpecializationMapEntry{.constantID = 0, .offset = 0, .size = sizeof(std::uint32_t)},
        vk::SpecializationMapEntry{.constantID = 1, .offset = sizeof(std::uint32_t), .size = sizeof(std::uint32_t)},
        vk::SpecializationMapEntry{.constantID = 2, .offset = 2 * sizeof(std::uint32_t), .size = sizeof(std::uint32_t)}};
    const vk::SpecializationInfo cast_spec{.mapEntryCount = static_cast<std::uint32_t>(cast_entries.size()), .pMapEntries = cast_entries.data(),
                                           .dataSize = sizeof(cast_constants), .pData = cast_constants.data()};
    cast_pipeline_ = make_compute_pipeline(context, sort_layout_, visibility_cast_comp_spv, &cast_spec);
  }

  // The draws write the map buffer, not attachments: a render pass without any, one framebuffer
  // the size of a map for all of them. Buffer accesses are ordered by pipeline barriers (here and
  // pass_sequence.h), so the render pass needs no dependencies.
  const vk::SubpassDescription subpass{.pipelineBindPoint = vk::PipelineBindPoint::eGraphics};
  render_pass_ = context.kept<vk::raii::RenderPass>("visibility, no attachments", [&] {
    return vk::raii::RenderPass(device, vk::RenderPassCreateInfo{.subpassCount = 1, .pSubpasses = &subpass});
  });
  framebuffer_ = vk::raii::Framebuffer(device, vk::FramebufferCreateInfo{.renderPass = render_pass_, .attachmentCount = 0,
                                                                        .width = resolution, .height = resolution, .layers = 1});

  pipeline_layout_ = make_pipeline_layout(context, set_, kPushStages, sizeof(VisibilityPush));
  // The two draws' pipelines differ only in their stages (and so topology); the rest of
  // their state is constant. Each is kept by the context, keyed by its stages' SPIR-V.
  const auto graphics_pipeline = [&](const char* name, std::initializer_list<ShaderStage> stages) {
    std::string key = std::string(name) + "|layout:" + kept_key(pipeline_layout_) + "|render_pass:" + kept_key(render_pass_);
    for (const ShaderStage& stage : stages) key += "|" + kept_key(stage.spirv);
    return context.kept<vk::raii::Pipeline>(key, [&] {
      std::vector<vk::raii::ShaderModule> modules;
      std::vector<vk::PipelineShaderStageCreateInfo> stage_infos;
      bool tessellated = false;
      for (const ShaderStage& stage : stages) {
        modules.push_back(context.create_shader(stage.spirv));
        stage_infos.push_back({.stage = stage.stage, .module = *modules.back(), .pName = "main"});
        tessellated = tessellated || stage.stage == vk::ShaderStageFlagBits::eTessellationControl;
      }
      // The vertex shaders pull their corners from storage buffers (visibility_pull.h).
      const vk::PipelineVertexInputStateCreateInfo vertex_input{};
      // The cut path: each piece one 3-point patch, cut per shooter by visibility.tesc.glsl.
      const vk::PipelineInputAssemblyStateCreateInfo assembly{.topology = tessellated ? vk::PrimitiveTopology::ePatchList
                                                                                      : vk::PrimitiveTopology::eTriangleList};
      const vk::PipelineTessellationStateCreateInfo tessellation{.patchControlPoints = 3};
      // Each map is drawn at its shooter's own side (info.w), in that corner of its layer.
      const vk::PipelineViewportStateCreateInfo viewport_state{.viewportCount = 1, .scissorCount = 1};
      const std::array<vk::DynamicState, 2> dynamic_states = {vk::DynamicState::eViewport, vk::DynamicState::eScissor};
      const vk::PipelineDynamicStateCreateInfo dynamic{.dynamicStateCount = dynamic_states.size(), .pDynamicStates = dynamic_states.data()};
      // No culling: a one-sided surface still blocks light from behind (as in the reference).
      const vk::PipelineRasterizationStateCreateInfo raster{.polygonMode = vk::PolygonMode::eFill,
                                                            .cullMode = vk::CullModeFlagBits::eNone,
                                                            .frontFace = vk::FrontFace::eCounterClockwise, .lineWidth = 1.0f};
      const vk::PipelineMultisampleStateCreateInfo multisample{.rasterizationSamples = vk::SampleCountFlagBits::e1};
      return vk::raii::Pipeline(device, context.pipeline_cache(),
                                vk::GraphicsPipelineCreateInfo{.stageCount = static_cast<std::uint32_t>(stage_infos.size()),
                                                               .pStages = stage_infos.data(),
                                                               .pVertexInputState = &vertex_input, .pInputAssemblyState = &assembly,
                                                               .pTessellationState = tessellated ? &tessellation : nullptr,
                                                               .pViewportState = &viewport_state, .pRasterizationState = &raster,
                                                               .pMultisampleState = &multisample, .pDynamicState = &dynamic,
                                                               .layout = pipeline_layout_, .renderPass = render_pass_, .subpass = 0});
    });
  };
  using Stage = vk::ShaderStageFlagBits;
  cut_pipeline_ = graphics_pipeline("visibility cut", {{Stage::eVertex, visibility_vert_spv},
                                                       {Stage::eTessellationControl, visibility_tesc_spv},
                                                       {Stage::eTessellationEvaluation, visibility_tese_spv},
                                                       {Stage::eFragment, visibility_frag_spv}});
  whole_pipeline_ = graphics_pipeline("visibility whole", {{Stage::eVertex, visibility_whole_vert_spv}, {Stage::eFragment, visibility_frag_spv}});
}

void VisibilityPass::record_sort(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count) const {
  // (The previous batch's draws, which read the lists, are ordered by the barrier that starts the
  // submission: pass_sequence.h.)
  // A margin of 1% on a cluster's angle keeps float rounding from calling whole a cluster whose
  // pieces the tessellation stages would have cut.
  const VisibilitySortPush push{.piece_count = piece_count_, .group_count = sort_groups_,
                                .max_chord2 = 4 * std::sin(0.5f * max_edge_angle_) * std::sin(0.5f * max_edge_angle_),
                                .whole_angle = 0.99f * max_edge_angle_, .pieces_per_draw = pieces_per_draw_,
                                .draws_per_list = draws_per_list_, .small_pixels = small_pixels_, .resolution = resolution_,
                                .shooter_count = shooter_count, .cast_cut = cast_cut_ ? 1u : 0u,
                                .cast_unit_side = cast_.unit_side(), .cast_chunk_units = cast_.chunk_units()};
  const vk::MemoryBarrier step{.srcAccessMask = vk::AccessFlagBits::eShaderWrite, .dstAccessMask = vk::AccessFlagBits::eShaderRead};
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, sort_layout_, 0, sort_set_.set(), nullptr);
  cmd.pushConstants<VisibilitySortPush>(sort_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, sort_count_pipeline_);
  cmd.dispatch(sort_groups_, shooter_count, 1);
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, vk::PipelineStageFlagBits::eComputeShader, {}, step, nullptr, nullptr);
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, scan_pipeline_);
  cmd.dispatch(shooter_count, 1, 1);
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, vk::PipelineStageFlagBits::eComputeShader, {}, step, nullptr, nullptr);
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, sort_write_pipeline_);
  cmd.dispatch(sort_groups_, shooter_count, 1);
  if (small_pixels_ > 0) {
    // The small pieces, on the same grid, from the count run's bits (the writing run declares
    // them too, so they are ordered after it as well).
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, vk::PipelineStageFlagBits::eComputeShader, {}, step, nullptr, nullptr);
    cmd.bindPipeline(vk::PipelineBindPoint::eCompute, raster_pipeline_);
    cmd.dispatch(cluster_count_, 1, 1);
  }
  if (cast_cut_) {
    // The cut pieces, from the list the counting run made. (Its atomics commute with the
    // rasteriser's, but the barrier keeps synchronization validation from calling the two
    // writes a hazard.)
    const vk::MemoryBarrier listed{.srcAccessMask = vk::AccessFlagBits::eShaderWrite,
                                   .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite |
                                                    vk::AccessFlagBits::eIndirectCommandRead};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader,
                        vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eDrawIndirect, {}, listed, nullptr, nullptr);
    cmd.bindPipeline(vk::PipelineBindPoint::eCompute, cast_pipeline_);
    cmd.dispatchIndirect(*cast_work_.buffer, 0);
  }
  // The draws read the lists; the merge draw reads and empties the small maps.
  const vk::MemoryBarrier lists_ready{.srcAccessMask = vk::AccessFlagBits::eShaderWrite,
                                      .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite |
                                                       vk::AccessFlagBits::eIndirectCommandRead};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader,
                      vk::PipelineStageFlagBits::eDrawIndirect | vk::PipelineStageFlagBits::eVertexShader |
                          vk::PipelineStageFlagBits::eFragmentShader,
                      {}, lists_ready, nullptr, nullptr);
}

void VisibilityPass::record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count,
                            std::span<const std::uint32_t> sides) const {
  shooter_count = std::min(shooter_count, layers_);
  const auto side_of = [&](std::uint32_t slot) { return slot < sides.size() ? std::clamp(sides[slot], 1u, resolution_) : resolution_; };
  // The previous batch's receivers read the mask; the barrier that starts the submission puts the
  // clear after them. The steps below depend on each other, inside the pass.
  cmd.fillBuffer(*visible_mask_.buffer, 0, VK_WHOLE_SIZE, 0);
  // Each map emptied: the rows of its layer its side uses (a smaller map, fewer bytes).
  for (std::uint32_t slot = 0; slot < shooter_count; ++slot) {
    const std::uint32_t side = side_of(slot);
    const vk::DeviceSize row = vk::DeviceSize{resolution_} * sizeof(std::uint64_t);
    cmd.fillBuffer(*id_maps_.buffer, vk::DeviceSize{slot} * resolution_ * row, side * row, 0xffffffffu);
  }
  // The cast pass's dispatch: no workgroups until the sort lists some records and counts the
  // chunks of their boxes (visibility_cast.comp.glsl says why chunks).
  cmd.updateBuffer<std::uint32_t>(*cast_work_.buffer, 0, std::array<std::uint32_t, 4>{0, 0, 0, 0});
  const vk::MemoryBarrier after_clear{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                      .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eFragmentShader | vk::PipelineStageFlagBits::eComputeShader,
                      {}, after_clear, nullptr, nullptr);
  if (shooter_count > 0) record_sort(cmd, shooter_count);

  constexpr vk::DeviceSize kDrawStride = sizeof(vk::DrawIndirectCommand);
  for (std::uint32_t slot = 0; slot < shooter_count; ++slot) {
    // Only the map's own corner is drawn: a smaller map costs what its pixels cost.
    const std::uint32_t side = side_of(slot);
    const vk::Rect2D area{.offset = {0, 0}, .extent = {side, side}};
    cmd.beginRenderPass(vk::RenderPassBeginInfo{.renderPass = render_pass_, .framebuffer = *framebuffer_, .renderArea = area},
                        vk::SubpassContents::eInline);
    cmd.setViewport(0, vk::Viewport{.x = 0, .y = 0, .width = float(side), .height = float(side), .minDepth = 0, .maxDepth = 1});
    cmd.setScissor(0, area);
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eGraphics, pipeline_layout_, 0, set_.set(), nullptr);
    // An edge cut into segments of angle a misplaces its outline by about side x a^2 pixels, so a
    // smaller map keeps the same error in pixels with segments sqrt(resolution / side) as wide. (The
    // sort's whole-or-cut choice keeps the full map's angle, which only cuts more.)
    const float edge_angle = max_edge_angle_ * std::sqrt(float(resolution_) / float(side));
    const VisibilityPush push{.slot = slot, .map_resolution = side, .max_edge_angle = edge_angle, .piece_count = piece_count_,
                              .resolution = resolution_, .pad0 = 0, .pad1 = 0, .pad2 = 0};
    cmd.pushConstants<VisibilityPush>(pipeline_layout_, kPushStages, 0, push);
    // The whole pieces, then the cut ones: each list's draws as visibility_scan.comp.glsl wrote them.
    const std::array<vk::Pipeline, 2> paths = {whole_pipeline_, cut_pipeline_};
    for (std::uint32_t list = 0; list < 2; ++list) {
      cmd.bindPipeline(vk::PipelineBindPoint::eGraphics, paths[list]);
      for (std::uint32_t d = 0; d < draws_per_list_; ++d)
        cmd.drawIndirect(*draws_.buffer, ((slot * 2 + list) * draws_per_list_ + d) * kDrawStride, 1, kDrawStride);
    }
    cmd.endRenderPass();
  }
}

std::vector<BufferUse> VisibilityPass::uses() const {
  // One use per buffer: the two sets share some (the shooters, the corners, the lists).
  std::vector<BufferUse> merged;
  const auto add = [&](const BufferUse& use) {
    for (BufferUse& m : merged)
      if (m.buffer == use.buffer) {
        m.stages |= use.stages, m.reads |= use.reads, m.writes |= use.writes;
        return;
      }
    merged.push_back(use);
  };
  for (const BufferUse& use : set_.buffer_uses()) add(use);
  for (const BufferUse& use : sort_set_.buffer_uses()) add(use);
  add({.buffer = &visible_mask_, .name = "VisibleMask", .stages = vk::PipelineStageFlagBits::eTransfer,
       .reads = {}, .writes = vk::AccessFlagBits::eTransferWrite});  // the clear
  add({.buffer = &id_maps_, .name = "IdMaps", .stages = vk::PipelineStageFlagBits::eTransfer,
       .reads = {}, .writes = vk::AccessFlagBits::eTransferWrite});  // the clear
  add({.buffer = &cast_work_, .name = "CastWork", .stages = vk::PipelineStageFlagBits::eTransfer | vk::PipelineStageFlagBits::eDrawIndirect,
       .reads = vk::AccessFlagBits::eIndirectCommandRead, .writes = vk::AccessFlagBits::eTransferWrite});  // the reset, the dispatch
  add({.buffer = &draws_, .name = "Draws", .stages = vk::PipelineStageFlagBits::eDrawIndirect,
       .reads = vk::AccessFlagBits::eIndirectCommandRead, .writes = {}});
  return merged;
}

}  // namespace radbake::gpu
