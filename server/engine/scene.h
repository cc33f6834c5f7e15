// A glTF 2.0 scene flattened to world-space triangles, materials and punctual lights.
//
// Units (docs/units.md): positions in metres; a material's emission (emissiveFactor x
// KHR_materials_emissive_strength x emissiveTexture) is the surface's radiance L; its exitance is
// pi*L per emitting face. Point and spot light intensity (colour x intensity) is a radiant
// intensity I (per sr); a directional light's is the irradiance on a surface facing it.
#pragma once

#include <array>
#include <map>
#include <cstdint>
#include <filesystem>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "math.h"

namespace radbake {

// A scene the loader refuses; the message names the offending glTF element.
class SceneError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A decoded texture in linear RGB (sRGB-encoded images are linearised when decoded).
struct Texture {
  int width = 0, height = 0;
  std::vector<float> rgb;  // row-major, 3 floats per pixel
  bool repeat_s = true, repeat_t = true;
  bool mirror_s = false, mirror_t = false;

  // Bilinear lookup honouring the sampler's wrap modes.
  Vec3 sample(Vec2 uv) const;
};

struct TextureRef {
  int texture = -1;  // index into Scene::textures, -1 = none
  int texcoord = 0;  // TEXCOORD_n set (0 or 1)
  // KHR_texture_transform as a 2 x 3 matrix, row-major: the extension's offset x rotation x scale,
  // with the rotation turning the UVs counter-clockwise (the image clockwise), as its examples do.
  std::array<double, 6> uv_transform{1, 0, 0, 0, 1, 0};

  Vec2 transformed(Vec2 uv) const {
    const auto& m = uv_transform;
    return {m[0] * uv.x + m[1] * uv.y + m[2], m[3] * uv.x + m[4] * uv.y + m[5]};
  }
};

struct Material {
  std::string name;
  Vec3 base_color{1, 1, 1};  // diffuse reflectance rho
  TextureRef base_color_texture;
  Vec3 emission{0, 0, 0};  // radiance L = emissiveFactor x emissive strength
  TextureRef emissive_texture;
  bool double_sided = false;
};

struct Triangle {
  std::array<Vec3, 3> position;  // world space, counter-clockwise seen from the front
  std::array<Vec2, 3> uv0{}, uv1{};
  bool has_uv0 = false, has_uv1 = false;
  // The author's shading normals (NORMAL, world space, unit) where the primitive has them: they
  // say where the surface is meant to look smooth, so the lightmap's seams there are stitched
  // (seams.h). Without them glTF shades flat.
  std::array<Vec3, 3> shading_normal{};
  bool has_normals = false;
  int material = 0;  // index into Scene::materials
  // Where it came from, for messages and for writing the result back into the glTF.
  int node = -1, mesh = -1, primitive = -1;
  int instance = -1;  // index into Scene::nodes: the visit of `node` that drew this triangle
  std::array<std::uint32_t, 3> vertex{};  // vertex indices within the primitive
  bool flipped = false;  // winding reversed because the node's transform mirrors
  // Receives and emits on both faces: its material's doubleSided, until lightmap.two_sided
  // decides otherwise for faces whose back lies inside a solid (sidedness.h).
  bool double_sided = false;

  Vec3 normal() const { return normalize(cross(position[1] - position[0], position[2] - position[0])); }
  double area() const { return 0.5 * length(cross(position[1] - position[0], position[2] - position[0])); }
};

struct Light {
  enum class Type { point, spot, directional };
  Type type = Type::point;
  std::string name;
  Vec3 intensity{1, 1, 1};  // colour x intensity
  Vec3 position{};          // world space (point, spot)
  Vec3 direction{0, 0, -1}; // world space, the way light travels (spot, directional)
  double inner_cone = 0, outer_cone = kPi / 4;  // radians (spot)
  double range = 0;         // ignored: radbake uses the physical inverse-square law
  // As the file had it, for scene.glb: its colour, intensity (before lights.units) and the node
  // visit (Scene::nodes) that placed it; -1 for lights the bake adds (the environment).
  Vec3 gltf_color{1, 1, 1};
  double gltf_intensity = 1;
  int instance = -1;
};

struct LoadReport {
  std::size_t degenerate_triangles = 0;  // zero-area triangles dropped
  std::size_t skipped_primitives = 0;    // points and lines
  std::vector<std::string> warnings;
};

// The node tree as the default scene's traversal met it, one entry per visit (a node drawn
// twice, which glTF forbids but files do, is two entries): scene.glb writes it back.
struct SceneNode {
  std::string name;
  int parent = -1;                   // index into Scene::nodes; -1 for a root
  Matrix local{};                    // column-major, as glTF stores it
  // The input's translation, rotation and scale as given, empty where it gave none or gave a
  // matrix: scene.glb writes a node as the input did, since an animation may only target TRS.
  std::vector<double> translation, rotation, scale;
  Matrix world{};
  int mesh = -1;                     // the input's mesh index; -1 for none
  std::string mesh_name;
  // Carried through to scene.glb, not baked (the bake takes the bind pose, the base shape and
  // the rest transforms): the input's node index, its skin and camera (indices into
  // Scene::skins and Scene::cameras, -1 for none) and its morph weights.
  int source = -1;
  int skin = -1;
  int camera = -1;
  std::vector<double> weights;
};

// What scene.glb keeps for an engine although the bake does not use it, as the file had it.
// Node references are the input's node indices (SceneNode::source); scene.glb maps them to the
// first visit of that node.
struct Skin {
  std::string name;
  std::vector<int> joints;
  int skeleton = -1;
  std::vector<float> inverse_bind_matrices;  // 16 per joint, column-major; empty: identities
};

struct Animation {
  struct Sampler {
    std::string interpolation;  // LINEAR, STEP or CUBICSPLINE
    std::vector<float> input;   // key times, seconds
    std::vector<float> output;  // `components` floats per value
    int components = 0;
  };
  struct Channel {
    int sampler = 0;  // index into samplers
    int node = -1;    // the input's node index
    std::string path; // translation, rotation, scale or weights
  };
  std::string name;
  std::vector<Sampler> samplers;
  std::vector<Channel> channels;
};

struct Camera {
  std::string name;
  bool perspective = true;
  double aspect_ratio = 0, yfov = 0;  // perspective; aspect 0 = the viewport's
  double xmag = 0, ymag = 0;          // orthographic
  double znear = 0, zfar = 0;         // zfar 0 = infinite (perspective)
};

// A primitive's vertex attribute that the bake does not use but scene.glb writes back (TANGENT,
// COLOR_n, TEXCOORD_n for n >= 2, JOINTS_n and WEIGHTS_n, application-specific _NAME ones), as
// the file had it: mesh space, `components` floats per vertex, indexed by Triangle::vertex.
// JOINTS_n are integers (written back as UNSIGNED_SHORT); a morph target's POSITION, NORMAL and
// TANGENT displacements are kept the same way, with the target's index.
struct VertexAttribute {
  std::string name;
  int components = 0;
  std::vector<float> values;
  int target = -1;         // morph target index; -1 for the primitive's own attribute
  bool integers = false;   // JOINTS_n: joint indices, exact in a float up to 2^24
};

struct Scene {
  std::vector<Triangle> triangles;
  std::vector<SceneNode> nodes;
  std::map<std::pair<int, int>, std::vector<VertexAttribute>> kept_attributes;  // by (mesh, primitive)
  std::vector<Material> materials;
  std::vector<Texture> textures;
  std::vector<Light> lights;
  std::vector<Skin> skins;
  std::vector<Animation> animations;
  std::vector<Camera> cameras;
  std::map<int, std::vector<double>> mesh_weights;  // the input mesh's default morph weights
  LoadReport report;
  Vec3 bounds_min{}, bounds_max{};
  bool every_triangle_has_uv1 = false;

  double diagonal() const { return length(bounds_max - bounds_min); }
};

// Reads glTF 2.0 JSON or GLB from memory. Only GLB buffers and data: URIs are read; anything
// else (files, network) is refused. Throws SceneError naming the offending element.
Scene load_scene(std::span<const std::uint8_t> bytes);
// A GLB or .gltf file; a .gltf's buffers and images may be files in its own folder (packed by
// gltf_pack.h's rules first, the ones the client applies before upload).
Scene load_scene_file(const std::filesystem::path& path);

// Decodes sRGB to linear (the glTF transfer function).
float srgb_to_linear(float encoded);

}  // namespace radbake
