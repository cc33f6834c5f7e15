#include "gltf_builder.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include <tiny_gltf.h>

namespace radbake::test {
namespace {

template <typename T>
int push_accessor(tinygltf::Model& model, const std::vector<T>& data, int component_type, int type, int count,
                  bool bounds, int components) {
  auto& buffer = model.buffers[0].data;
  while (buffer.size() % 4) buffer.push_back(0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = buffer.size();
  view.byteLength = data.size() * sizeof(T);
  const auto* bytes = reinterpret_cast<const unsigned char*>(data.data());
  buffer.insert(buffer.end(), bytes, bytes + view.byteLength);
  model.bufferViews.push_back(view);
  tinygltf::Accessor acc;
  acc.bufferView = static_cast<int>(model.bufferViews.size()) - 1;
  acc.componentType = component_type;
  acc.type = type;
  acc.count = static_cast<std::size_t>(count);
  if (bounds) {
    acc.minValues.assign(components, 1e300);
    acc.maxValues.assign(components, -1e300);
    for (std::size_t i = 0; i < data.size(); ++i) {
      acc.minValues[i % components] = std::min<double>(acc.minValues[i % components], data[i]);
      acc.maxValues[i % components] = std::max<double>(acc.maxValues[i % components], data[i]);
    }
  }
  model.accessors.push_back(acc);
  return static_cast<int>(model.accessors.size()) - 1;
}

// Quaternion turning -Z (a glTF light's direction) onto `dir`.
std::vector<double> rotation_to(Vec3 dir) {
  const Vec3 from{0, 0, -1};
  dir = normalize(dir);
  const double c = dot(from, dir);
  if (c < -1 + 1e-12) return {1, 0, 0, 0};  // half turn about x
  const Vec3 axis = cross(from, dir);
  const double w = 1 + c;
  const double len = std::sqrt(dot(axis, axis) + w * w);
  return {axis.x / len, axis.y / len, axis.z / len, w / len};
}

}  // namespace

int push_floats(tinygltf::Model& model, const std::vector<float>& values, int type, bool bounds) {
  const int components = tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(type));
  return push_accessor(model, values, TINYGLTF_COMPONENT_TYPE_FLOAT, type, static_cast<int>(values.size()) / components, bounds, components);
}

int push_shorts(tinygltf::Model& model, const std::vector<std::uint16_t>& values, int type) {
  const int components = tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(type));
  return push_accessor(model, values, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, type, static_cast<int>(values.size()) / components, false,
                       components);
}

int SceneBuilder::add_material(const MaterialSpec& spec) {
  materials_.push_back(spec);
  return static_cast<int>(materials_.size()) - 1;
}

void SceneBuilder::add_mesh(const std::vector<Vec3>& positions, const std::vector<std::uint32_t>& indices, int material,
                            const std::vector<Vec2>& uv1, const std::vector<Vec2>& uv0, const std::vector<Vec3>& normals) {
  meshes_.push_back({positions, indices, uv0, uv1, material, normals, {}});
}

void SceneBuilder::add_quad(Vec3 corner, Vec3 u, Vec3 v, int material, int n) {
  std::vector<Vec3> positions;
  std::vector<Vec2> uv0;
  std::vector<std::uint32_t> indices;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      positions.push_back(corner + u * (double(i) / n) + v * (double(j) / n));
      uv0.push_back({double(i) / n, double(j) / n});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto a = static_cast<std::uint32_t>(j * (n + 1) + i), b = a + 1, c = a + static_cast<std::uint32_t>(n + 1) + 1,
                 d = a + static_cast<std::uint32_t>(n + 1);
      indices.insert(indices.end(), {a, b, c, a, c, d});
    }
  add_mesh(positions, indices, material, {}, uv0);
}

void SceneBuilder::add_box_interior(Vec3 lo, Vec3 hi, int material, int n) {
  const Vec3 d = hi - lo;
  const Vec3 ex{d.x, 0, 0}, ey{0, d.y, 0}, ez{0, 0, d.z};
  add_quad(lo, ez, ex, material, n);             // floor, normal +y
  add_quad(lo + ey, ex, ez, material, n);        // ceiling, normal -y
  add_quad(lo, ex, ey, material, n);             // z = lo, normal +z
  add_quad(lo + ez, ey, ex, material, n);        // z = hi, normal -z
  add_quad(lo, ey, ez, material, n);             // x = lo, normal +x
  add_quad(lo + ex, ez, ey, material, n);        // x = hi, normal -x
}

void SceneBuilder::add_attribute(const std::string& name, int components, const std::vector<float>& values) {
  meshes_.back().attributes.emplace_back(name, components, values);
}

void SceneBuilder::add_sphere(Vec3 centre, double radius, int rings, int segments, int material) {
  std::vector<Vec3> positions, normals;
  std::vector<std::uint32_t> indices;
  for (int i = 0; i <= rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const double theta = kPi * i / rings, phi = 2 * kPi * j / segments;
      const Vec3 n{std::sin(theta) * std::cos(phi), std::cos(theta), std::sin(theta) * std::sin(phi)};
      positions.push_back(centre + n * radius);
      normals.push_back(n);
    }
  const auto ring = static_cast<std::uint32_t>(segments);
  for (std::uint32_t i = 0; i < static_cast<std::uint32_t>(rings); ++i)
    for (std::uint32_t j = 0; j < ring; ++j) {
      const std::uint32_t a = i * ring + j, b = i * ring + (j + 1) % ring, c = a + ring, d = b + ring;
      if (i > 0) indices.insert(indices.end(), {a, b, c});  // the poles' rings collapse to a point
      if (i + 1 < static_cast<std::uint32_t>(rings)) indices.insert(indices.end(), {b, d, c});
    }
  add_mesh(positions, indices, material, {}, {}, normals);
}

void SceneBuilder::add_box(Vec3 lo, Vec3 hi, int material, int n) {
  const Vec3 d = hi - lo;
  const Vec3 ex{d.x, 0, 0}, ey{0, d.y, 0}, ez{0, 0, d.z};
  add_quad(lo, ex, ez, material, n);             // bottom, normal -y
  add_quad(lo + ey, ez, ex, material, n);        // top, normal +y
  add_quad(lo, ey, ex, material, n);             // z = lo, normal -z
  add_quad(lo + ez, ex, ey, material, n);        // z = hi, normal +z
  add_quad(lo, ez, ey, material, n);             // x = lo, normal -x
  add_quad(lo + ex, ey, ez, material, n);        // x = hi, normal +x
}

void SceneBuilder::add_light(const LightSpec& spec) { lights_.push_back(spec); }

std::string SceneBuilder::write(bool binary) const {
  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "radbake tests";
  model.buffers.resize(1);
  for (const MaterialSpec& spec : materials_) {
    tinygltf::Material m;
    m.name = spec.name;
    m.pbrMetallicRoughness.baseColorFactor = {spec.base_color.x, spec.base_color.y, spec.base_color.z, 1};
    m.emissiveFactor = {spec.emissive.x, spec.emissive.y, spec.emissive.z};
    if (spec.emissive_strength != 1) {
      tinygltf::Value::Object o;
      o["emissiveStrength"] = tinygltf::Value(spec.emissive_strength);
      m.extensions["KHR_materials_emissive_strength"] = tinygltf::Value(o);
    }
    m.doubleSided = spec.double_sided;
    if (spec.texture_width > 0) {
      tinygltf::Image image;
      image.width = spec.texture_width;
      image.height = spec.texture_height;
      image.component = 3;
      image.bits = 8;
      image.pixel_type = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
      image.image = spec.texture_srgb;
      image.mimeType = "image/png";
      model.images.push_back(image);
      tinygltf::Sampler sampler;
      sampler.magFilter = TINYGLTF_TEXTURE_FILTER_NEAREST;
      sampler.wrapS = sampler.wrapT = TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
      model.samplers.push_back(sampler);
      tinygltf::Texture tex;
      tex.source = static_cast<int>(model.images.size()) - 1;
      tex.sampler = static_cast<int>(model.samplers.size()) - 1;
      model.textures.push_back(tex);
      m.pbrMetallicRoughness.baseColorTexture.index = static_cast<int>(model.textures.size()) - 1;
    }
    model.materials.push_back(m);
  }
  tinygltf::Scene scene;
  for (const Mesh& mesh : meshes_) {
    std::vector<float> pos;
    for (const Vec3& p : mesh.positions) pos.insert(pos.end(), {float(p.x), float(p.y), float(p.z)});
    tinygltf::Primitive prim;
    prim.mode = TINYGLTF_MODE_TRIANGLES;
    prim.material = mesh.material;
    const int count = static_cast<int>(mesh.positions.size());
    prim.attributes["POSITION"] = push_accessor(model, pos, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, count, true, 3);
    if (!mesh.normals.empty()) {
      std::vector<float> n;
      for (const Vec3& v : mesh.normals) n.insert(n.end(), {float(v.x), float(v.y), float(v.z)});
      prim.attributes["NORMAL"] = push_accessor(model, n, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, count, false, 3);
    }
    for (const auto& [name, components, values] : mesh.attributes) {
      static constexpr int kTypes[] = {0, TINYGLTF_TYPE_SCALAR, TINYGLTF_TYPE_VEC2, TINYGLTF_TYPE_VEC3, TINYGLTF_TYPE_VEC4};
      prim.attributes[name] = push_accessor(model, values, TINYGLTF_COMPONENT_TYPE_FLOAT, kTypes[components], count, false, components);
    }
    for (int set = 0; set < 2; ++set) {
      const auto& uv = set == 0 ? mesh.uv0 : mesh.uv1;
      if (uv.empty()) continue;
      std::vector<float> data;
      for (const Vec2& t : uv) data.insert(data.end(), {float(t.x), float(t.y)});
      prim.attributes["TEXCOORD_" + std::to_string(set)] =
          push_accessor(model, data, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC2, count, false, 2);
    }
    prim.indices = push_accessor(model, mesh.indices, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR,
                                 static_cast<int>(mesh.indices.size()), false, 1);
    tinygltf::Mesh m;
    m.primitives.push_back(prim);
    model.meshes.push_back(m);
    tinygltf::Node node;
    node.mesh = static_cast<int>(model.meshes.size()) - 1;
    model.nodes.push_back(node);
    scene.nodes.push_back(static_cast<int>(model.nodes.size()) - 1);
  }
  for (const LightSpec& spec : lights_) {
    tinygltf::Light light;
    light.type = spec.type;
    light.color = {spec.color.x, spec.color.y, spec.color.z};
    light.intensity = spec.intensity;
    light.spot.innerConeAngle = spec.inner_cone;
    light.spot.outerConeAngle = spec.outer_cone;
    model.lights.push_back(light);
    tinygltf::Node node;
    node.translation = {spec.position.x, spec.position.y, spec.position.z};
    node.rotation = rotation_to(spec.direction);
    tinygltf::Value::Object ext;
    ext["light"] = tinygltf::Value(static_cast<int>(model.lights.size()) - 1);
    node.extensions["KHR_lights_punctual"] = tinygltf::Value(ext);
    model.nodes.push_back(node);
    scene.nodes.push_back(static_cast<int>(model.nodes.size()) - 1);
  }
  if (!lights_.empty()) model.extensionsUsed.push_back("KHR_lights_punctual");
  model.scenes.push_back(scene);
  model.defaultScene = 0;
  for (const auto& change : edits_) change(model);
  std::ostringstream out;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&model, out, false, binary)) throw std::runtime_error("test scene: tinygltf cannot write");
  return out.str();
}

std::vector<std::uint8_t> SceneBuilder::glb() const {
  const std::string bytes = write(true);
  return {bytes.begin(), bytes.end()};
}

std::string SceneBuilder::gltf_json() const { return write(false); }

std::string cornell_box_path() { return RADBAKE_SOURCE_DIR "/scenes/cornell_box.glb"; }

void write_separate_gltf(const std::vector<std::uint8_t>& glb, const std::filesystem::path& gltf, const std::string& bin_uri,
                         const std::string& bin_file, bool external_images) {
  const auto u32 = [&](std::size_t at) {
    std::uint32_t v;
    std::memcpy(&v, glb.data() + at, 4);
    return v;
  };
  if (glb.size() < 28 || std::memcmp(glb.data(), "glTF", 4) != 0) throw std::runtime_error("write_separate_gltf: not a GLB");
  const std::uint32_t json_length = u32(12);
  nlohmann::json doc = nlohmann::json::parse(glb.begin() + 20, glb.begin() + 20 + json_length);
  const std::size_t bin_at = 20 + json_length + 8;
  const std::uint64_t bin_length = doc["buffers"][0]["byteLength"].get<std::uint64_t>();
  const std::filesystem::path folder = gltf.parent_path();
  const auto write = [](const std::filesystem::path& path, const std::uint8_t* data, std::size_t count) {
    std::filesystem::create_directories(path.parent_path());
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(count));
    if (!out) throw std::runtime_error("write_separate_gltf: cannot write " + path.string());
  };
  write(folder / bin_file, glb.data() + bin_at, bin_length);
  doc["buffers"][0]["uri"] = bin_uri;
  if (external_images && doc.contains("images")) {
    for (std::size_t i = 0; i < doc["images"].size(); ++i) {
      nlohmann::json& image = doc["images"][i];
      std::vector<unsigned char> bytes;
      if (image.contains("bufferView")) {
        const nlohmann::json& view = doc["bufferViews"][image["bufferView"].get<std::size_t>()];
        const auto* at = glb.data() + bin_at + view.value("byteOffset", std::size_t{0});
        bytes.assign(at, at + view["byteLength"].get<std::size_t>());
      } else if (image.contains("uri")) {  // tinygltf embeds images as data: URIs
        std::string mime;
        if (!tinygltf::DecodeDataURI(&bytes, mime, image["uri"].get<std::string>(), 0, false))
          throw std::runtime_error("write_separate_gltf: images[" + std::to_string(i) + "]: not a data: URI");
      } else {
        continue;
      }
      const bool jpeg = bytes.size() > 2 && bytes[0] == 0xff && bytes[1] == 0xd8;
      const std::string name = "images/" + std::to_string(i) + (jpeg ? ".jpg" : ".png");
      write(folder / name, bytes.data(), bytes.size());
      image.erase("bufferView");
      image.erase("mimeType");
      image["uri"] = name;
    }
  }
  const std::string text = doc.dump(1);
  write(gltf, reinterpret_cast<const std::uint8_t*>(text.data()), text.size());
}

}  // namespace radbake::test
