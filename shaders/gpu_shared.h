// GPU-visible structs, declared once for GLSL and C++ (C++ static_asserts their sizes).
// std430 / push-constant layout: 4-byte scalars and 16-byte vectors, structs padded to 16.
#ifndef RADBAKE_GPU_SHARED_H
#define RADBAKE_GPU_SHARED_H

#ifdef __cplusplus
#include <cstdint>
namespace radbake::gpu {
using uint = std::uint32_t;
struct vec4 {
  float x, y, z, w;
};
struct uvec4 {
  uint x, y, z, w;
};
#endif

// ---- shaders/unshot_power.comp.glsl: shooter selection ----------------------------------------
// Per span of `span` consecutive elements (a power of two up to the group size): the largest
// unshot power (U_r + U_g + U_b) * area, the element holding it, and the span's total unshot
// power (for the residual). Small scenes use short spans, so a batch finds K candidates.
struct UnshotPowerPush {
  uint element_count;
  uint span;
  uint pad0, pad1;
};
#define UNSHOT_POWER_GROUP_SIZE 256

// ---- shaders/patch_power.comp.glsl: unshot power per patch of texels -------------------------
struct PatchPowerPush {
  uint patch_count;
  uint pad0, pad1, pad2;
};
#define PATCH_POWER_GROUP_SIZE 64

// ---- shooters: what one visibility map is rendered from and what the receivers gather --------
#define SHOOTER_ELEMENT 0u      // one face of a texel element (a two-sided element is two shooters)
#define SHOOTER_POINT 1u        // one hemisphere of a point light (a point light is two shooters)
#define SHOOTER_SPOT 2u         // a spot light: its cone fits the hemisphere around its direction
#define SHOOTER_DIRECTIONAL 3u  // an orthographic map along the light's direction
#define GPU_MAX_BATCH 32        // shooters per pass; the visible-triangle mask holds one bit each
#define SHOOTER_RIM_INSIDE 1u   // info.z: a receiver at d.z == 0 counts as inside the hemisphere
#define SHOOTER_LIGHT_RAYS 2u   // info.z: a light of the scene, whose receivers test their own rays (gpu.light_shadows)

struct Shooter {
  vec4 origin;        // xyz: element centre or light position (metres, from the scene bounds' centre); w: eye offset along axis_z
  vec4 axis_z;        // hemisphere axis (the facing normal; directional: towards the light); w: element area
  vec4 axis_x;        // tangent frame; w: directional: the map's half extent
  vec4 axis_y;        // w: share of the element's exitance sent through this face (0.5 two-sided, else 1)
  vec4 power;         // rgb: unshot radiosity U (W/m^2) or light intensity (W/sr); w: depth range (m)
  vec4 spot;          // xyz: spot direction; w: cos(outer cone)
  vec4 shape;         // the emitter's shape, by type: x: spot: cos(inner cone); y, z: element
                      // (texel or patch): its sides along axis_x, axis_y (m); w: lights: the
                      // hemisphere's integral of the falloff (sr; 2 pi for a point light)
  uvec4 info;         // x: SHOOTER_*; y: element index (0xffffffff for lights); z: SHOOTER_RIM_INSIDE, SHOOTER_LIGHT_RAYS bits;
                      // w: its visibility map's side, pixels (at most the maps' allocated side; gpu_solver.cpp map_side)
};

// ---- shaders/visibility*.glsl: the stereographic ID/depth map of one shooter ------------------
struct VisibilityPush {
  uint slot;             // which shooter of the batch, and which layer of the map
  uint map_resolution;   // pixels per side: the shooter's info.w (the map fills that corner of its layer)
  float max_edge_angle;  // radians: edges are cut until no segment subtends more at the eye
  uint piece_count;      // pieces in the scene; slot s's drawn pieces start at s * piece_count
  uint resolution;       // the maps' allocated side: their row stride
  uint pad0, pad1, pad2;
};

// ---- shaders/visibility_sort.comp.glsl, visibility_scan.comp.glsl: what each map draws --------
// Per shooter, each piece (triangle of the visibility mesh) is left out (wholly behind the
// shooter's plane), drawn as it is (no edge subtends more than max_edge_angle: the tessellation
// stages would leave it whole), or drawn through the tessellation stages to be cut.
#define PIECE_CULLED 0u
#define PIECE_WHOLE 1u
#define PIECE_CUT 2u
#define PIECE_SMALL 3u  // wholly in front and a few pixels wide: visibility_raster.comp draws it
#define PIECE_CAST 4u   // would be cut; with cast_cut visibility_cast.comp finds its pixels instead
#define PIECE_CLASS_WORDS 4u  // uvec2 of piece bits per (slot, cluster): small, whole, cut, cast
#define VISIBILITY_SORT_GROUP_SIZE 64  // clusters per workgroup
#define SORT_CLUSTER_PIECES 64u        // consecutive pieces per cluster (one bounding sphere)
// visibility_cast.comp.glsl: at most this many iterations per piece and invocation, each over
// one block of CAST_BLOCK x CAST_BLOCK pixels; a (slot, cluster)'s boxes larger than that are
// shared by more workgroups (the sort counts them per record).
#define CAST_STEPS_PER_PIECE 896u
#define CAST_BLOCK 4u
struct VisibilitySortPush {
  uint piece_count;
  uint group_count;      // sort workgroups per shooter
  float max_chord2;      // (2 sin(max_edge_angle / 2))^2: an edge bends where its unit directions' chord is longer
  float whole_angle;     // max_edge_angle less a margin: a cluster is whole where its longest edge < nearest distance x this
  uint pieces_per_draw;  // the scan splits each list into draws of at most this many pieces
  uint draws_per_list;   // ceil(piece_count / pieces_per_draw)
  float small_pixels;    // pieces wholly in front spanning fewer map pixels each way are PIECE_SMALL (0: none)
  uint resolution;       // the maps' allocated side (a shooter's map side where its info.w is 0; the maps' row stride)
  uint shooter_count;    // the batch's (the rasteriser loops over them)
  uint cast_cut;         // 1: the pieces that bend are PIECE_CAST, not PIECE_CUT
  uint cast_unit_side;   // the cast pass tests pixels in squares of this side (CAST_BLOCK, or 1: every pixel)
  uint cast_chunk_units; // and one workgroup at most this many squares of each box (VisibilityPass::CastPlan)
};

// ---- shaders/receivers.comp.glsl: form factors and visibility for every texel ----------------
struct ReceiverPush {
  uint element_count;
  uint shooter_count;
  uint subdisks;          // m: the shooter is split into m x m sub-disks
  uint near_subdisks;     // at least this many per side within two shooter widths
  float receiver_offset;  // absolute depth tolerance of the visibility test (m)
  float depth_bias;       // relative depth tolerance of the visibility test (docs/gpu.md)
  uint test_visibility;   // 0: the effect plan skipped the maps, every facing receiver sees the shooter (docs/effects.md)
  uint receiver_count;    // invocation k computes element receiver_index[k] (the effect plan's receivers)
  uint map_resolution;    // the maps' allocated side: their row stride (VisibilityPass::resolution)
  uint pad1, pad2, pad3;
};
#define RECEIVER_GROUP_SIZE 64
// TriangleNeighbours: per scene triangle and edge k (corner k to k + 1), the triangle across it,
// with TRIANGLE_WINDING_FLIPS set where the two run the edge the same way (their windings, so
// their normals, disagree), or one of the two values below (receivers.comp's walk for lights).
#define TRIANGLE_BOUNDARY 0xffffffffu     // no triangle shares the edge
#define TRIANGLE_NON_MANIFOLD 0xfffffffeu // three or more do
#define TRIANGLE_WINDING_FLIPS 0x80000000u
// Triangles a light's visibility walk visits from each start: 8 left a sphere's shadow edges
// over-dark at 64^2 maps, where the walk crosses several facets a pixel. Per receiver and light
// at most 9 x 24 steps and 45 more for the nine lookups and their dedupe, so a receiver pair's
// batch of 32 lights 2 x 32 x 261 = 16,704 loop iterations, below lavapipe's 65,535.
#define LIGHT_WALK_STEPS 24u
#define RECEIVER_TEXELS 2  // receivers per invocation: a workgroup covers RECEIVER_GROUP_SIZE x this
#define MAX_SUBDISKS 32u  // per side, near a large patch

// ---- shaders/shot_scale.comp.glsl: what each shot may deliver (docs/gpu.md "Conservation") ---
// One workgroup per shooter: the receivers' gathered sum against the share of the hemisphere
// its visibility map shows covered. Writes one ShotScale (as a vec4) per slot.
struct ShotScalePush {
  uint group_count;     // the receivers' partial sums per slot (one per subgroup of the pass)
  uint normalize;       // 0: scale 1 (solver.normalize_shots=off); the sums are still reported
  uint closed_override; // SHOT_CLOSED_FROM_MAP, or with no maps (docs/effects.md) SHOT_CLOSED / SHOT_OPEN
  uint map_resolution;  // the maps' allocated side: their row stride
};
#define SHOT_CLOSED_FROM_MAP 0u
#define SHOT_CLOSED 1u
#define SHOT_OPEN 2u
#define SHOT_SCALE_GROUP_SIZE 256
// x: the factor every receiver's share of this shot is multiplied by; y: gathered, the sum over
// receivers of factor x area (m^2 for elements: F(A_i -> all) A_i w_i; sr for lights); z: the
// whole hemisphere in the same unit (w_i A_i; the falloff's integral); w: 1 if the map is closed.

// ---- shaders/shot_apply.comp.glsl: the batch's light added to every receiver --------------
struct ShotApplyPush {
  uint element_count;
  uint shooter_count;
  uint reflect_onward;  // 0: direct light only (effects.interreflection): U does not grow
  uint receiver_count;  // invocation k updates element receiver_index[k]
  uint grey;            // 1: every channel is the same (effects.colour): one is computed
  uint pad0, pad1, pad2;
};
#define SHOT_APPLY_GROUP_SIZE 64

#ifdef __cplusplus
static_assert(sizeof(UnshotPowerPush) == 16);
static_assert(sizeof(Shooter) == 128);
static_assert(sizeof(PatchPowerPush) == 16);
static_assert(sizeof(VisibilityPush) == 32);
static_assert(sizeof(VisibilitySortPush) == 48);
static_assert(sizeof(ReceiverPush) == 48);
static_assert(sizeof(ShotScalePush) == 16);
static_assert(sizeof(ShotApplyPush) == 32);
}  // namespace radbake::gpu
#endif

#endif
