// The visibility pass (shaders/visibility*.glsl): for each shooter of a batch, the scene rendered
// through the stereographic projection of the shooter's hemisphere into one layer of a buffer
// of (depth, triangle id) pixels, and the shooter's bit set in a visible-triangle mask. A sort
// (visibility_sort.comp.glsl, visibility_scan.comp.glsl) first lists per shooter the pieces its
// map draws: none wholly behind the shooter's plane, and only those with an edge that bends
// through the tessellation stages; the rest are drawn whole, which costs lavapipe a quarter.
#pragma once

#include <span>
#include <vector>

#include "context.h"
#include "descriptors.h"
#include "gpu_shared.h"

namespace radbake::gpu {

struct VisibilityVertex {
  float x, y, z;          // world space
  std::uint32_t triangle;  // the scene triangle this piece came from
};

// How the cast pass (visibility_cast.comp.glsl) chooses the pixels it tests: by blocks, leaving
// out those that cannot hold the piece, or every pixel of the piece's box. The same maps either
// way. `automatic`: blocks wherever the device's subgroups have 8 invocations or more (lavapipe's
// do); the others for tests.
enum class CastBlocks { automatic, always, never };

class VisibilityPass {
 public:
  // `shooters` holds up to `layers` Shooter structs; `planes` one vec4 (unit normal, n . p) per
  // scene triangle, which also sizes the mask. `vertices` is a triangle list (its pieces); each
  // piece is cut, per shooter, until no edge segment subtends more than `max_edge_angle` radians.
  // Pieces wholly in front that span fewer than `small_pixels` pixels of a map are rasterised in
  // compute (visibility_raster.comp.glsl); 0 draws every piece.
  // `cast_cut`: the pieces that would be cut are found pixel by pixel in compute instead
  // (visibility_cast.comp.glsl); else they go through the tessellation stages. `cast_blocks`:
  // how the cast chooses the pixels it tests (CastBlocks).
  VisibilityPass(const Context& context, std::span<const VisibilityVertex> vertices, std::span<const float> planes,
                 std::uint32_t resolution, std::uint32_t layers, const Buffer& shooters, float max_edge_angle,
                 Memory memory = Memory::host, float small_pixels = 0.0f, bool cast_cut = false,
                 CastBlocks cast_blocks = CastBlocks::automatic);

  // Clears the mask, sorts the pieces and renders shooters 0 .. shooter_count-1, each map at its
  // side in `sides` (pixels, at most resolution(); the shooters' info.w, which the receivers read;
  // missing: resolution()), in that corner of its layer.
  void record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count, std::span<const std::uint32_t> sides = {}) const;
  // What record() reads and writes (both descriptor sets, and the mask's clear), for the barriers
  // the orchestrator places (pass_sequence.h). The id maps are ordered by the render pass.
  std::vector<BufferUse> uses() const;

  const Buffer& visible_mask() const { return visible_mask_; }
  const Buffer& planes() const { return planes_; }
  // The maps: per layer resolution() x resolution() 64-bit values, depth bits << 32 | triangle,
  // all ones where empty (a map of side n uses the top-left n x n of its layer).
  const Buffer& id_maps() const { return id_maps_; }
  std::uint32_t resolution() const { return resolution_; }  // the maps' allocated side, the largest a map may use
  std::uint32_t piece_count() const { return piece_count_; }
  // What the last batch's sort listed (for tests, in host memory): per slot, the WHOLE then the CUT pieces, and
  // per slot and list `draws_per_list()` VkDrawIndirectCommand.
  const Buffer& drawn_pieces() const { return drawn_pieces_; }
  const Buffer& draws() const { return draws_; }
  std::uint32_t draws_per_list() const { return draws_per_list_; }
  std::uint32_t pieces_per_draw() const { return pieces_per_draw_; }  // 128 under AddressSanitizer, else all
  // Per slot and cluster, PIECE_CLASS_WORDS uvec2 of a bit per piece: rasterised, whole, cut, cast (the sort's, for tests).
  const Buffer& piece_classes() const { return piece_classes_; }

  // The graphics stages read the shooter (binding 0) and the push constants.
  // How the cast pass (visibility_cast.comp.glsl) covers a box: by blocks, chunk_blocks per box
  // and workgroup, or every pixel, pixels_per_step per iteration (2 where a whole map fits one
  // workgroup's chunk with two, maps to 338^2, fastest there; else 8, so fewer workgroups share
  // a box). A record gets as many workgroups as its largest box has chunks (the sort counts
  // them, in squares of unit_side pixels, chunk_units per chunk).
  struct CastPlan {
    std::uint32_t pixels_per_step = 2, chunk_blocks = 0;
    bool blocks = false;
    std::uint32_t unit_side() const { return blocks ? CAST_BLOCK : 1; }
    std::uint32_t chunk_units() const { return blocks ? chunk_blocks : CAST_STEPS_PER_PIECE * pixels_per_step * SORT_CLUSTER_PIECES; }
  };

  static constexpr vk::ShaderStageFlags kPushStages = vk::ShaderStageFlagBits::eVertex | vk::ShaderStageFlagBits::eTessellationControl |
                                                      vk::ShaderStageFlagBits::eTessellationEvaluation |
                                                      vk::ShaderStageFlagBits::eFragment;

 private:
  void record_sort(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count) const;

  std::uint32_t resolution_, layers_;
  float max_edge_angle_, small_pixels_;
  bool cast_cut_;
  CastPlan cast_;
  std::uint32_t piece_count_, cluster_count_, sort_groups_, pieces_per_draw_, draws_per_list_;
  DescriptorSet set_, sort_set_;
  Buffer corners_, planes_, visible_mask_;
  Buffer cluster_bounds_, drawn_pieces_, group_counts_, group_offsets_, draws_, piece_classes_, id_maps_, cast_work_;
  vk::raii::Framebuffer framebuffer_ = nullptr;
  // Kept by the context (Context::kept), alike for every bake on it.
  vk::RenderPass render_pass_;
  vk::PipelineLayout pipeline_layout_, sort_layout_;
  vk::Pipeline whole_pipeline_, cut_pipeline_;
  vk::Pipeline sort_count_pipeline_, sort_write_pipeline_, scan_pipeline_, raster_pipeline_, cast_pipeline_;
};

}  // namespace radbake::gpu
