// Builds small glTF scenes in the tests themselves, so every test scene goes through the real
// loader (GLB bytes -> load_scene).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <tuple>
#include <vector>

#include "math.h"
#include "scene.h"

namespace tinygltf {
class Model;
}

namespace radbake::test {

struct MaterialSpec {
  std::string name = "grey";
  Vec3 base_color{0.5, 0.5, 0.5};
  Vec3 emissive{0, 0, 0};         // emissiveFactor
  double emissive_strength = 1;   // KHR_materials_emissive_strength, written when != 1
  bool double_sided = false;
  // Optional baseColorTexture: width x height linear-encoded... written as sRGB 8-bit RGB.
  int texture_width = 0, texture_height = 0;
  std::vector<std::uint8_t> texture_srgb;  // 3 bytes per pixel
};

struct LightSpec {
  std::string type = "point";  // point, spot, directional
  Vec3 color{1, 1, 1};
  double intensity = 1;
  Vec3 position{};
  Vec3 direction{0, -1, 0};    // the way light travels
  double inner_cone = 0, outer_cone = kPi / 4;
};

class SceneBuilder {
 public:
  int add_material(const MaterialSpec& spec);
  // World-space triangles as one mesh and node; counter-clockwise front faces.
  // `normals`, one per position: written as NORMAL (the shading normals) when given.
  void add_mesh(const std::vector<Vec3>& positions, const std::vector<std::uint32_t>& indices, int material,
                const std::vector<Vec2>& uv1 = {}, const std::vector<Vec2>& uv0 = {}, const std::vector<Vec3>& normals = {});
  // A parallelogram corner, corner+u, corner+u+v, corner+v, split into n x n quads; its front
  // face is cross(u, v).
  void add_quad(Vec3 corner, Vec3 u, Vec3 v, int material, int subdivisions = 1);
  // The six inner faces of an axis-aligned box, facing inward.
  void add_box_interior(Vec3 lo, Vec3 hi, int material, int subdivisions = 1);
  // The six outer faces of an axis-aligned box, facing outward: a closed solid.
  void add_box(Vec3 lo, Vec3 hi, int material, int subdivisions = 1);
  // Another vertex attribute for the last mesh added: `components` floats per vertex.
  void add_attribute(const std::string& name, int components, const std::vector<float>& values);
  // A latitude-longitude sphere, `rings` x `segments` facets facing out, its vertices shared and
  // their NORMALs the sphere's (smooth shading), as a modelling tool exports one.
  void add_sphere(Vec3 centre, double radius, int rings, int segments, int material);
  void add_light(const LightSpec& spec);
  // Changes the tinygltf model just before it is written, for what the builder has no call for
  // (skins, animations, cameras). Meshes are nodes 0.. in the order added, then the lights;
  // push_accessor below adds data.
  void edit(std::function<void(tinygltf::Model&)> change) { edits_.push_back(std::move(change)); }

  std::vector<std::uint8_t> glb() const;
  std::string gltf_json() const;  // the same scene as glTF JSON with a data: URI buffer
  Scene load() const { return load_scene(glb()); }

 private:
  struct Mesh {
    std::vector<Vec3> positions;
    std::vector<std::uint32_t> indices;
    std::vector<Vec2> uv0, uv1;
    int material;
    std::vector<Vec3> normals;
    std::vector<std::tuple<std::string, int, std::vector<float>>> attributes;
  };
  std::vector<MaterialSpec> materials_;
  std::vector<Mesh> meshes_;
  std::vector<LightSpec> lights_;
  std::vector<std::function<void(tinygltf::Model&)>> edits_;
  std::string write(bool binary) const;
};

// `values` as a new accessor of `model` (tightly packed in buffer 0), `type` a TINYGLTF_TYPE_*;
// floats, or unsigned shorts (not normalized, as JOINTS_n are). `bounds` adds min and max.
int push_floats(tinygltf::Model& model, const std::vector<float>& values, int type, bool bounds = false);
int push_shorts(tinygltf::Model& model, const std::vector<std::uint16_t>& values, int type);

// The scene file for the Cornell box committed in the repository.
std::string cornell_box_path();

// Writes a GLB as Blender's "glTF Separate" would: `gltf` (JSON) with its BIN chunk as the file
// `bin_file` beside it, named by `bin_uri` (percent-encoded as the file's URI), and with
// `external_images` each embedded image as images/<index>.<png|jpg> beside it.
void write_separate_gltf(const std::vector<std::uint8_t>& glb, const std::filesystem::path& gltf, const std::string& bin_uri,
                         const std::string& bin_file, bool external_images = true);

}  // namespace radbake::test
