// GPU passes on the default device (lavapipe in CI) with the Khronos validation layer on: any
// validation message fails the test.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "context.h"
#include "descriptors.h"
#include "gpu_shared.h"
#include "gpu_support.h"
#include "pass_sequence.h"
#include "spirv_reflect.h"
#include "shaders/receivers.comp.h"
#include "shaders/shot_apply.comp.h"
#include "shaders/visibility.frag.h"
#include "shaders/visibility.vert.h"
#include "unshot_power.h"
#include "visibility.h"

namespace radbake::gpu {
namespace {

using test::validated_context;

// Not parameterized; ValidatedTest's check, as a plain fixture.
class GpuTest : public test::ValidatedTest<int> {};

TEST_F(GpuTest, ContextIsHeadlessAndNamesItsDevice) {
  EXPECT_FALSE(validated_context().device_name().empty());
  EXPECT_THROW(Context(ContextOptions{.device = "no such device anywhere", .validation = false}), VulkanError);
}

// The passes' layouts come from their SPIR-V (descriptors.h): what the GLSL declares is what the
// layout gets, with each binding's name and whether the shader writes it; the build names the
// same bindings as constants (shaders/tools/spirv_bindings.cpp); and a broken module fails with
// the pass's name.
TEST_F(GpuTest, BindingsAreReflectedFromTheShaders) {
  using spirv::ResourceKind;
  const auto receivers = spirv::reflect(receivers_comp_spv, "receivers.comp");
  ASSERT_EQ(receivers.size(), 14u) << "receivers.comp.glsl declares bindings 0 to 13";
  for (std::uint32_t b = 0; b < receivers.size(); ++b) {
    EXPECT_EQ(receivers[b].binding, b);
    const ResourceKind expected = b == 9 ? ResourceKind::storage_buffer  // the subgroups' sums
                                         : ResourceKind::storage_texel_buffer;
    EXPECT_EQ(receivers[b].kind, expected) << "binding " << b;
  }
  EXPECT_EQ(receivers[0].name, "shooters");
  EXPECT_EQ(receivers[0].format, spirv::TexelFormat::rgba32ui) << "read as words: info's integers are denormal as floats";
  EXPECT_EQ(receivers[9].name, "GroupGathered");
  EXPECT_TRUE(receivers[9].writes) << "writeonly buffer GroupGathered";
  EXPECT_FALSE(receivers[9].reads);
  EXPECT_EQ(receivers[9].format, spirv::TexelFormat::unknown) << "a buffer has no texel format";
  // A texel buffer is named by its variable, and carries the format its view must have.
  EXPECT_EQ(receivers[5].name, "id_maps");
  EXPECT_EQ(receivers[5].format, spirv::TexelFormat::rg32ui);
  EXPECT_TRUE(receivers[5].reads) << "readonly uimageBuffer id_maps";
  EXPECT_FALSE(receivers[5].writes);
  EXPECT_EQ(receivers[8].name, "shot_factor");
  EXPECT_EQ(receivers[8].format, spirv::TexelFormat::r32f);
  EXPECT_TRUE(receivers[8].writes) << "writeonly imageBuffer shot_factor";
  EXPECT_FALSE(receivers[8].reads);
  EXPECT_EQ(receivers[1].format, spirv::TexelFormat::rgba32f);
  EXPECT_TRUE(receivers[1].reads) << "readonly imageBuffer position_area";
  EXPECT_FALSE(receivers[1].writes);
  const auto apply = spirv::reflect(shot_apply_comp_spv, "shot_apply.comp");
  ASSERT_GT(apply.size(), 1u);
  EXPECT_EQ(apply[1].kind, ResourceKind::uniform_buffer) << "the scales, a uniform block";
  EXPECT_EQ(apply[1].name, "ShotScales");
  // The generated constants are the reflected numbers.
  EXPECT_EQ(receivers_comp_binding::shot_factor, 8u);
  EXPECT_EQ(receivers_comp_binding::id_maps, 5u);
  EXPECT_EQ(visibility_frag_binding::VisibleMask, 1u);

  const auto vertex = spirv::reflect(visibility_vert_spv, "visibility.vert");
  ASSERT_EQ(vertex.size(), 2u) << "the cut path's vertex stage pulls the corners and the sort's lists";
  EXPECT_EQ(vertex[0].binding, 3u);
  EXPECT_EQ(vertex[1].kind, ResourceKind::storage_texel_buffer);
  EXPECT_EQ(vertex[0].format, spirv::TexelFormat::rgba32ui) << "the corners, read as uints so the triangle's bits stay exact";
  const auto fragment = spirv::reflect(visibility_frag_spv, "visibility.frag");
  ASSERT_EQ(fragment.size(), 4u) << "the shooters, the visible-triangle mask, the planes and the maps";
  EXPECT_EQ(fragment[0].kind, ResourceKind::storage_texel_buffer) << "the shooters (shooters.h)";
  EXPECT_TRUE(fragment[1].reads && fragment[1].writes) << "the mask is read and written (atomicOr)";
  EXPECT_EQ(fragment[3].name, "IdMaps");
  EXPECT_EQ(fragment[3].binding, 10u);
  EXPECT_TRUE(fragment[3].reads && fragment[3].writes) << "the maps are read and written (atomicMin)";

  // Cut inside an instruction (each starts with its word count in the high half): a cut between
  // two would leave a shorter module that is still whole.
  std::size_t cut = 5;  // the header's words
  while (cut < 40 || (receivers_comp_spv[cut] >> 16) < 2) cut += receivers_comp_spv[cut] >> 16;
  const std::vector<std::uint32_t> truncated(receivers_comp_spv, receivers_comp_spv + cut + 1);
  try {
    spirv::reflect(truncated, "receivers.comp");
    ADD_FAILURE() << "a truncated module was accepted";
  } catch (const spirv::ReflectError& e) {
    EXPECT_NE(std::string(e.what()).find("receivers.comp"), std::string::npos) << e.what();
  }
  EXPECT_THROW(spirv::reflect(std::vector<std::uint32_t>{1, 2, 3, 4, 5}, "garbage"), spirv::ReflectError);
  EXPECT_THROW(DescriptorSet(validated_context(), "garbage", {{vk::ShaderStageFlagBits::eCompute, truncated}}), VulkanError)
      << "the context's reflection reports a broken module as a VulkanError";
}

// The orchestrator's barriers (pass_sequence.h) come from what the passes read and write: one
// where a pass reads what an earlier one wrote, an execution dependency where one overwrites
// what an earlier one read, and none between passes that share nothing.
TEST_F(GpuTest, BarriersFollowWhatThePassesReadAndWrite) {
  Context& context = validated_context();
  const Buffer a = context.create_buffer(64), b = context.create_buffer(64);
  const auto compute = vk::PipelineStageFlags(vk::PipelineStageFlagBits::eComputeShader);
  const auto read = [&](const Buffer& buffer) {
    return BufferUse{.buffer = &buffer, .name = "r", .stages = compute, .reads = vk::AccessFlagBits::eShaderRead, .writes = {}};
  };
  const auto write = [&](const Buffer& buffer) {
    return BufferUse{.buffer = &buffer, .name = "w", .stages = compute, .reads = {}, .writes = vk::AccessFlagBits::eShaderWrite};
  };
  std::vector<PassSequence::Emitted> emitted;
  context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    PassSequence passes(context, cmd);
    passes.run("writes a", {write(a)}, [] {});
    passes.run("reads b", {read(b)}, [] {});         // shares nothing with "writes a": no barrier
    passes.run("reads a", {read(a)}, [] {});         // read after write
    passes.run("reads a again", {read(a)}, [] {});   // read after read: none
    passes.run("writes b", {write(b)}, [] {});      // write after read
    passes.finish_for_host();
    emitted = passes.emitted();
  });
  ASSERT_EQ(emitted.size(), 3u);
  EXPECT_EQ(emitted[0].before_pass, "reads a");
  EXPECT_EQ(emitted[0].src_access, vk::AccessFlags(vk::AccessFlagBits::eShaderWrite));
  EXPECT_EQ(emitted[0].dst_access, vk::AccessFlags(vk::AccessFlagBits::eShaderRead));
  EXPECT_EQ(emitted[1].before_pass, "writes b");
  EXPECT_EQ(emitted[1].src_stages, compute) << "waits on the readers";
  EXPECT_EQ(emitted[1].src_access, vk::AccessFlags{}) << "after reads only an execution dependency is needed";
  EXPECT_EQ(emitted[2].before_pass, "host");
  EXPECT_EQ(emitted[2].dst_access, vk::AccessFlags(vk::AccessFlagBits::eHostRead));
}

// Validation includes synchronization validation, so a barrier the orchestrator failed to place
// fails the tests: two writes of one buffer with nothing between them are reported.
TEST_F(GpuTest, AMissingBarrierIsAValidationError) {
  // Its own context, so the messages are its own; never destroyed, like the shared one.
  static Context* own = new Context(ContextOptions{.validation = true, .synchronization_validation = true});
  Context& context = *own;
  const Buffer buffer = context.create_buffer(64, vk::BufferUsageFlagBits::eTransferDst);
  context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    cmd.fillBuffer(*buffer.buffer, 0, VK_WHOLE_SIZE, 1);
    cmd.fillBuffer(*buffer.buffer, 0, VK_WHOLE_SIZE, 2);
  });
  const auto messages = context.validation_messages();
  ASSERT_FALSE(messages.empty()) << "two unordered writes went unreported";
  EXPECT_NE(messages.front().find("SYNC-HAZARD-WRITE-AFTER-WRITE"), std::string::npos) << messages.front();
}

TEST_F(GpuTest, AnUnwrittenBindingFailsWithThePassAndBindingNamed) {
  Context& context = validated_context();
  const DescriptorSet set(context, "receivers.comp", {{vk::ShaderStageFlagBits::eCompute, receivers_comp_spv}});
  Buffer buffer = context.create_buffer(256, vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eUniformBuffer);
  namespace binding = receivers_comp_binding;
  for (std::uint32_t b : {binding::shooters, binding::position_area, binding::normal_sided, binding::element_triangle, binding::visible_mask,
                          binding::planes, binding::shot_factor, binding::GroupGathered, binding::receiver_index, binding::receiver_slots})
    set.write_buffer(b, buffer);
  try {
    (void)set.set();
    ADD_FAILURE() << "a set with bindings 5, 7, 12 and 13 unwritten was handed out";
  } catch (const VulkanError& e) {
    EXPECT_NE(std::string(e.what()).find("receivers.comp: binding 5"), std::string::npos) << e.what();
  }
  EXPECT_THROW(set.write_buffer(14, buffer), VulkanError) << "no stage declares binding 14";
}

TEST_F(GpuTest, UnshotPowerPassFindsTheSameShooterAsTheCpu) {
  Context& context = validated_context();
  std::mt19937 random(42);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  for (std::uint32_t count : {1u, 255u, 256u, 257u, 10000u, 70001u}) {
    Buffer unshot = context.create_buffer(count * 4 * sizeof(float));
    Buffer area = context.create_buffer(count * sizeof(float));
    auto u = unshot.as<float>();
    auto a = area.as<float>();
    std::uint32_t expected = 0;
    float best = -1;
    double total = 0;
    for (std::uint32_t i = 0; i < count; ++i) {
      for (int c = 0; c < 4; ++c) u[4 * i + c] = unit(random);  // the fourth is padding: ignored
      a[i] = unit(random) * 1e-3f;
      const float power = (u[4 * i] + u[4 * i + 1] + u[4 * i + 2]) * a[i];
      total += power;
      if (power > best) best = power, expected = i;
    }
    UnshotPowerPass pass(context, unshot, area, count, 8);
    context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
      PassSequence passes(context, cmd);
      passes.run("selection", pass.uses(), [&] { pass.record(cmd); });
      passes.finish_for_host();
    });
    EXPECT_NEAR(pass.total_power(), total, 1e-5 * total);
    const auto top = pass.brightest_groups(8);
    ASSERT_EQ(top.size(), std::min<std::size_t>(count, 8));  // spans shrink so there are 8 candidates
    EXPECT_EQ(top[0].element, expected) << count << " elements";
    EXPECT_FLOAT_EQ(top[0].power, best);
    for (std::size_t k = 1; k < top.size(); ++k) EXPECT_GE(top[k - 1].power, top[k].power);
  }
}


// The visibility sort (visibility_sort.comp.glsl) against the classification it stands for, in
// double precision on the host: per shooter, every piece reaching in front of its plane is drawn
// once, every piece with an edge over the angle goes through the tessellation stages, pieces
// wholly behind are mostly left out and never cut, and the lists keep the mesh's order. The mesh mixes tight
// clusters (decided whole) with scattered pieces (decided one by one); the shooters stand among
// them, so both happen, and one is a directional light (every piece whole).
TEST_F(GpuTest, VisibilitySortListsWhatTheTessellationStagesWouldDraw) {
  Context& context = validated_context();
  std::mt19937 random(7);
  std::uniform_real_distribution<float> unit(-1.0f, 1.0f);
  const auto random_vec = [&](float scale) { return std::array<float, 3>{scale * unit(random), scale * unit(random), scale * unit(random)}; };
  std::vector<VisibilityVertex> corners;
  constexpr std::uint32_t kClusters = 80;
  for (std::uint32_t c = 0; c < kClusters; ++c) {
    const bool tight = c % 3 != 0;
    const auto centre = random_vec(5.0f);
    for (std::uint32_t k = 0; k < SORT_CLUSTER_PIECES * 3; ++k) {
      const auto offset = random_vec(tight ? 0.05f : 4.0f);
      corners.push_back({centre[0] + offset[0], centre[1] + offset[1], centre[2] + offset[2],
                         static_cast<std::uint32_t>(corners.size() / 3)});
    }
  }
  corners.resize(corners.size() - 3 * 17);  // the last cluster is partial
  const std::uint32_t pieces = static_cast<std::uint32_t>(corners.size() / 3);
  std::vector<float> planes(4 * pieces, 0.0f);
  for (std::uint32_t t = 0; t < pieces; ++t) planes[4 * t + 2] = 1.0f;  // unused by the sort

  constexpr std::uint32_t kShooters = 6;
  Buffer shooters = context.create_buffer(GPU_MAX_BATCH * sizeof(Shooter));
  auto shooter = shooters.as<Shooter>();
  std::vector<std::array<std::array<double, 3>, 4>> frames;  // eye, x, y, z
  for (std::uint32_t s = 0; s < kShooters; ++s) {
    const auto eye = random_vec(4.0f);
    auto z = random_vec(1.0f);
    const double zl = std::sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    for (float& v : z) v = static_cast<float>(v / zl);
    // x: any unit vector normal to z; y = z x x.
    std::array<float, 3> x = std::abs(z[0]) < 0.9f ? std::array<float, 3>{0, -z[2], z[1]} : std::array<float, 3>{-z[2], 0, z[0]};
    const double xl = std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (float& v : x) v = static_cast<float>(v / xl);
    const std::array<float, 3> y = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
    shooter[s] = Shooter{.origin = {eye[0], eye[1], eye[2], 0.0f}, .axis_z = {z[0], z[1], z[2], 1e-4f},
                         .axis_x = {x[0], x[1], x[2], 10.0f}, .axis_y = {y[0], y[1], y[2], 1.0f},
                         .power = {1, 1, 1, 30.0f}, .spot = {}, .shape = {},
                         .info = {s == kShooters - 1 ? SHOOTER_DIRECTIONAL : SHOOTER_ELEMENT, 0, 0, 0}};
    frames.push_back({std::array<double, 3>{eye[0], eye[1], eye[2]}, {x[0], x[1], x[2]}, {y[0], y[1], y[2]}, {z[0], z[1], z[2]}});
  }
  const float max_edge_angle = static_cast<float>(8.0 * std::numbers::pi / 180);
  const VisibilityPass pass(context, corners, planes, 64, kShooters, shooters, max_edge_angle);
  context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    PassSequence passes(context, cmd);
    passes.run("visibility", pass.uses(), [&] { pass.record(cmd, kShooters); });
    passes.finish_for_host();
  });

  const auto drawn = pass.drawn_pieces().as<std::uint32_t>();
  const auto draws = pass.draws().as<vk::DrawIndirectCommand>();
  // Each list is split into draws_per_list draws of at most pieces_per_draw pieces (more than one
  // only under AddressSanitizer), in order.
  const std::uint32_t per_list = pass.draws_per_list(), per_draw = pass.pieces_per_draw();
  const auto list_length = [&](std::uint32_t s, std::uint32_t list, std::uint32_t start) {
    std::uint32_t length = 0;
    for (std::uint32_t k = 0; k < per_list; ++k) {
      const vk::DrawIndirectCommand draw = draws[(2 * s + list) * per_list + k];
      EXPECT_EQ(draw.vertexCount % 3, 0u);
      EXPECT_LE(draw.vertexCount / 3, per_draw);
      EXPECT_EQ(draw.instanceCount, 1u);
      if (draw.vertexCount > 0) { EXPECT_EQ(draw.firstVertex, 3 * (start + k * per_draw)) << "shooter " << s << " list " << list; }
      length += draw.vertexCount / 3;
    }
    return length;
  };
  std::uint32_t cut_total = 0, whole_total = 0, behind = 0, behind_drawn = 0;
  for (std::uint32_t s = 0; s < kShooters; ++s) {
    const std::uint32_t whole = list_length(s, 0, 0), cut = list_length(s, 1, whole);
    ASSERT_LE(whole + cut, pieces);
    whole_total += whole, cut_total += cut;
    const auto list = drawn.subspan(std::size_t{s} * pieces, whole + cut);
    std::vector<int> path(pieces, 0);  // 0 not drawn, 1 whole, 2 cut
    for (std::uint32_t k = 0; k < whole + cut; ++k) {
      ASSERT_LT(list[k], pieces);
      EXPECT_EQ(path[list[k]], 0) << "piece " << list[k] << " listed twice for shooter " << s;
      path[list[k]] = k < whole ? 1 : 2;
      if (k > 0 && k != whole) { EXPECT_LT(list[k - 1], list[k]) << "shooter " << s << ": the list left the mesh's order"; }
    }
    const auto& [eye, ax, ay, az] = frames[s];
    for (std::uint32_t t = 0; t < pieces; ++t) {
      if (s == kShooters - 1) {
        EXPECT_EQ(path[t], 1) << "a directional light's map bends nothing: piece " << t;
        continue;
      }
      std::array<std::array<double, 3>, 3> d;
      double lowest = 1e30, highest = -1e30;
      for (int k = 0; k < 3; ++k) {
        const VisibilityVertex& v = corners[3 * t + k];
        const double rel[3] = {v.x - eye[0], v.y - eye[1], v.z - eye[2]};
        const double local[3] = {rel[0] * ax[0] + rel[1] * ax[1] + rel[2] * ax[2], rel[0] * ay[0] + rel[1] * ay[1] + rel[2] * ay[2],
                                 rel[0] * az[0] + rel[1] * az[1] + rel[2] * az[2]};
        const double r = std::sqrt(local[0] * local[0] + local[1] * local[1] + local[2] * local[2]);
        for (int a = 0; a < 3; ++a) d[k][a] = local[a] / r;
        lowest = std::min(lowest, local[2]), highest = std::max(highest, local[2]);
      }
      double widest = 0;
      for (int k = 0; k < 3; ++k) {
        const auto& p = d[k];
        const auto& q = d[(k + 1) % 3];
        widest = std::max(widest, std::acos(std::clamp(p[0] * q[0] + p[1] * q[1] + p[2] * q[2], -1.0, 1.0)));
      }
      // Wholly behind: left out, or drawn whole in a far cluster that crosses the plane (the
      // clipper removes it); never sent to be cut.
      if (highest < -1e-4) { EXPECT_NE(path[t], 2) << "shooter " << s << ": piece " << t << " lies wholly behind the plane"; }
      behind_drawn += highest < -1e-4 && path[t] != 0;
      behind += highest < -1e-4;
      if (highest > 1e-4) { EXPECT_NE(path[t], 0) << "shooter " << s << ": piece " << t << " reaches in front and was left out"; }
      if (path[t] != 0 && widest > 1.001 * max_edge_angle) {
        EXPECT_EQ(path[t], 2) << "shooter " << s << ": piece " << t << " spans " << widest << " rad and was drawn whole";
      }
    }
  }
  // Both paths and the culling were exercised.
  EXPECT_GT(cut_total, 100u);
  EXPECT_GT(whole_total, 1000u);
  EXPECT_LT(whole_total + cut_total, kShooters * pieces);
  EXPECT_LT(behind_drawn, behind / 4) << "most pieces behind the shooters' planes are left out";

  // With the compute rasteriser (gpu.small_piece_pixels): every piece that reaches in front is
  // drawn or rasterised, never both, and the rasterised ones lie wholly in front and within that
  // many pixels of the 64-pixel map each way.
  constexpr float kSmallPixels = 6.0f;
  const VisibilityPass rasterising(context, corners, planes, 64, kShooters, shooters, max_edge_angle, Memory::host, kSmallPixels);
  context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    PassSequence passes(context, cmd);
    passes.run("visibility", rasterising.uses(), [&] { rasterising.record(cmd, kShooters); });
    passes.finish_for_host();
  });
  const auto small_drawn = rasterising.drawn_pieces().as<std::uint32_t>();
  const auto small_draws = rasterising.draws().as<vk::DrawIndirectCommand>();
  const auto classes = rasterising.piece_classes().as<std::uint32_t>();
  const std::uint32_t clusters_per_slot = static_cast<std::uint32_t>(classes.size() / (2 * PIECE_CLASS_WORDS * kShooters));  // one layer per shooter
  std::uint32_t rasterised_total = 0;
  for (std::uint32_t s = 0; s < kShooters; ++s) {
    std::vector<int> listed(pieces, 0);
    std::uint32_t length = 0;
    for (std::uint32_t list = 0; list < 2; ++list)
      for (std::uint32_t k = 0; k < per_list; ++k) length += small_draws[(2 * s + list) * per_list + k].vertexCount / 3;
    for (std::uint32_t k = 0; k < length; ++k) ++listed[small_drawn[std::size_t{s} * pieces + k]];
    const auto& [eye, ax, ay, az] = frames[s];
    for (std::uint32_t t = 0; t < pieces; ++t) {
      const std::uint32_t word = classes[2 * PIECE_CLASS_WORDS * (s * clusters_per_slot + t / SORT_CLUSTER_PIECES) + (t % SORT_CLUSTER_PIECES) / 32];
      const bool small = (word >> (t % 32)) & 1u;
      rasterised_total += small;
      EXPECT_LE(listed[t] + int(small), 1) << "shooter " << s << ": piece " << t << " listed twice or drawn and rasterised";
      double lowest = 1e30, highest = -1e30;
      std::array<double, 2> lo = {1e30, 1e30}, hi = {-1e30, -1e30};
      for (int k = 0; k < 3; ++k) {
        const VisibilityVertex& v = corners[3 * t + k];
        const double rel[3] = {v.x - eye[0], v.y - eye[1], v.z - eye[2]};
        double local[3];
        for (int a = 0; a < 3; ++a) local[a] = rel[0] * frames[s][1 + a][0] + rel[1] * frames[s][1 + a][1] + rel[2] * frames[s][1 + a][2];
        const double r = std::sqrt(local[0] * local[0] + local[1] * local[1] + local[2] * local[2]);
        // The map position: stereographic, or a directional light's orthographic one (half extent 10).
        const double mx = s == kShooters - 1 ? local[0] / 10 : local[0] / (r + local[2]);
        const double my = s == kShooters - 1 ? local[1] / 10 : local[1] / (r + local[2]);
        lo = {std::min(lo[0], mx), std::min(lo[1], my)}, hi = {std::max(hi[0], mx), std::max(hi[1], my)};
        lowest = std::min(lowest, local[2]), highest = std::max(highest, local[2]);
      }
      if (highest > 1e-4 || s == kShooters - 1) { EXPECT_EQ(listed[t] + int(small), 1) << "shooter " << s << ": piece " << t << " reaches in front and was left out"; }
      if (!small) continue;
      if (s != kShooters - 1) { EXPECT_GT(lowest, -1e-5) << "shooter " << s << ": rasterised piece " << t << " reaches behind the plane"; }
      EXPECT_LT(std::max(hi[0] - lo[0], hi[1] - lo[1]) * 32, kSmallPixels * 1.001) << "shooter " << s << ": rasterised piece " << t;
    }
  }
  EXPECT_GT(rasterised_total, 1000u);
}


// The cast pass (visibility_cast.comp.glsl) leaves out the blocks of a box that cannot hold its
// piece before testing their pixels. That must change no pixel: the maps come out the same bit
// for bit as when every pixel of every box is tested. Shooters just above a bumpy surface of
// small triangles, where the pieces next to the eye are cast, many of them slivers along the rim
// (the case the blocks are for), at 256^2 (one chunk of blocks per box) and 1024^2 (several).
TEST_F(GpuTest, CastBlocksLeftOutHoldNoPixelOfTheirPiece) {
  Context& context = validated_context();
  // Blocks need subgroups of 8 (visibility.cpp plan_cast refuses them otherwise, by name): lavapipe
  // on a CPU without AVX, or run with LP_NATIVE_VECTOR_WIDTH=128, has 4, and casts by pixels only.
  if (context.subgroup_size() < 8) GTEST_SKIP() << context.device_name() << ": subgroups of " << context.subgroup_size() << ", no blocks to compare";
  const auto height = [](float x, float y) { return 0.03f * std::sin(7.0f * x) * std::cos(5.0f * y); };
  std::vector<VisibilityVertex> corners;
  std::vector<float> planes;
  const auto add_triangle = [&](std::array<float, 3> a, std::array<float, 3> b, std::array<float, 3> c) {
    const std::uint32_t t = static_cast<std::uint32_t>(corners.size() / 3);
    for (const auto& p : {a, b, c}) corners.push_back({p[0], p[1], p[2], t});
    const std::array<float, 3> u = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    std::array<float, 3> n = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    const float length = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (float& x : n) x /= length;
    planes.insert(planes.end(), {n[0], n[1], n[2], n[0] * a[0] + n[1] * a[1] + n[2] * a[2]});
  };
  constexpr int kGrid = 48;
  for (int i = 0; i < kGrid; ++i)
    for (int j = 0; j < kGrid; ++j) {
      const float x0 = -0.5f + float(i) / kGrid, x1 = x0 + 1.0f / kGrid, y0 = -0.5f + float(j) / kGrid, y1 = y0 + 1.0f / kGrid;
      add_triangle({x0, y0, height(x0, y0)}, {x1, y0, height(x1, y0)}, {x1, y1, height(x1, y1)});
      add_triangle({x0, y0, height(x0, y0)}, {x1, y1, height(x1, y1)}, {x0, y1, height(x0, y1)});
    }
  // A few standing plates, so that some maps show pieces in front of others.
  add_triangle({-0.2f, 0.1f, 0.0f}, {0.2f, 0.1f, 0.0f}, {0.0f, 0.1f, 0.3f});
  add_triangle({0.15f, -0.3f, -0.05f}, {0.15f, 0.3f, -0.05f}, {0.15f, 0.0f, 0.2f});

  constexpr std::uint32_t kShooters = 4;
  Buffer shooters = context.create_buffer(GPU_MAX_BATCH * sizeof(Shooter));
  const std::array<std::array<float, 2>, kShooters> at = {{{0.013f, -0.021f}, {0.21f, 0.05f}, {-0.31f, 0.27f}, {-0.07f, -0.33f}}};
  const float max_edge_angle = static_cast<float>(8.0 * std::numbers::pi / 180);
  for (const std::uint32_t side : {256u, 1024u}) {
    auto shooter = shooters.as<Shooter>();
    for (std::uint32_t s = 0; s < kShooters; ++s) {
      const float x = at[s][0], y = at[s][1], e = 1e-3f;
      // The surface's normal there, and a tangent frame.
      std::array<float, 3> z = {-(height(x + e, y) - height(x - e, y)) / (2 * e), -(height(x, y + e) - height(x, y - e)) / (2 * e), 1.0f};
      const float zl = std::sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
      for (float& v : z) v /= zl;
      std::array<float, 3> tx = {z[2], 0.0f, -z[0]};
      const float xl = std::sqrt(tx[0] * tx[0] + tx[2] * tx[2]);
      for (float& v : tx) v /= xl;
      const std::array<float, 3> ty = {z[1] * tx[2] - z[2] * tx[1], z[2] * tx[0] - z[0] * tx[2], z[0] * tx[1] - z[1] * tx[0]};
      shooter[s] = Shooter{.origin = {x, y, height(x, y), 2e-3f}, .axis_z = {z[0], z[1], z[2], 1e-4f},
                           .axis_x = {tx[0], tx[1], tx[2], 0.0f}, .axis_y = {ty[0], ty[1], ty[2], 1.0f},
                           .power = {1, 1, 1, 4.0f}, .spot = {}, .shape = {},
                           .info = {SHOOTER_ELEMENT, s, 0, side}};
    }
    std::vector<std::vector<std::uint64_t>> maps;
    std::vector<std::vector<bool>> cast(kShooters, std::vector<bool>(corners.size() / 3, false));  // per slot: its cast pieces
    for (const CastBlocks blocks : {CastBlocks::always, CastBlocks::never}) {
      const VisibilityPass pass(context, corners, planes, side, kShooters, shooters, max_edge_angle, Memory::host, 0.0f, true, blocks);
      context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
        PassSequence passes(context, cmd);
        passes.run("visibility", pass.uses(), [&] { pass.record(cmd, kShooters); });
        passes.finish_for_host();
      });
      const auto pixels = pass.id_maps().as<const std::uint64_t>();
      maps.emplace_back(pixels.begin(), pixels.end());
      const auto classes = pass.piece_classes().as<const std::uint32_t>();
      const std::size_t clusters_per_slot = classes.size() / (2 * PIECE_CLASS_WORDS * kShooters);
      for (std::uint32_t slot = 0; slot < kShooters; ++slot)
        for (std::size_t c = 0; c < clusters_per_slot; ++c)
          for (std::uint32_t k = 0; k < SORT_CLUSTER_PIECES; ++k) {
            const std::uint32_t word = classes[2 * (PIECE_CLASS_WORDS * (slot * clusters_per_slot + c) + 3) + k / 32];
            const std::size_t piece = c * SORT_CLUSTER_PIECES + k;
            if ((word >> (k % 32)) & 1u && piece < cast[slot].size()) cast[slot][piece] = true;
          }
    }
    std::size_t differing = 0;
    for (std::size_t p = 0; p < maps[0].size(); ++p) differing += maps[0][p] != maps[1][p];
    EXPECT_EQ(differing, 0u) << side << "^2 maps";
    // The test means something only if the cast pieces show: the bumps next to each eye.
    for (std::uint32_t slot = 0; slot < kShooters; ++slot) {
      std::size_t by_cast = 0;
      for (std::size_t p = 0; p < std::size_t{side} * side; ++p) {
        const std::uint64_t pixel = maps[1][std::size_t{slot} * side * side + p];
        by_cast += pixel != ~std::uint64_t{0} && cast[slot][pixel & 0xffffffffu];
      }
      EXPECT_GT(by_cast, std::size_t{side} * side / 50) << side << "^2 map of shooter " << slot;
    }
  }
}

}  // namespace
}  // namespace radbake::gpu
