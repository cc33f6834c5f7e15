// The loader against malformed input: every failure is a SceneError naming what is wrong, never
// a crash (these tests run under AddressSanitizer and UBSan).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>

#include <nlohmann/json.hpp>

#include "daemon.h"
#include "gltf_builder.h"
#include "scene.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;

std::vector<std::uint8_t> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::vector<std::uint8_t> bytes_of(const std::string& s) { return {s.begin(), s.end()}; }

std::string load_error(const std::vector<std::uint8_t>& bytes) {
  try {
    load_scene(bytes);
  } catch (const SceneError& e) {
    return e.what();
  }
  return "";
}

// A small valid scene as glTF JSON (data: URI buffer), to edit in tests.
nlohmann::json small_scene_json() {
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, b.add_material({}));
  return nlohmann::json::parse(b.gltf_json());
}

std::vector<std::uint8_t> to_bytes(const nlohmann::json& j) { return bytes_of(j.dump()); }

TEST(Loader, LoadsTheCornellBox) {
  const Scene scene = load_scene_file(cornell_box_path());
  EXPECT_EQ(scene.triangles.size(), 32u);
  EXPECT_EQ(scene.materials.size(), 4u);
  EXPECT_TRUE(scene.report.warnings.empty());
  double emissive_area = 0;
  for (const Triangle& t : scene.triangles)
    if (scene.materials[t.material].emission.x > 0) emissive_area += t.area();
  EXPECT_NEAR(emissive_area, 0.01365, 1e-5);
  bool found_light = false;
  for (const Material& m : scene.materials)
    if (m.emission.x > 0) {
      found_light = true;
      EXPECT_NEAR(m.emission.x, 17, 1e-4);
      EXPECT_NEAR(m.emission.y, 12, 1e-4);
      EXPECT_NEAR(m.emission.z, 4, 1e-4);
    }
  EXPECT_TRUE(found_light);
}

TEST(Loader, EveryPrefixOfAValidGlbIsRefusedCleanly) {
  const std::vector<std::uint8_t> glb = read_file(cornell_box_path());
  ASSERT_GT(glb.size(), 100u);
  for (std::size_t n = 0; n < glb.size(); ++n) {
    std::vector<std::uint8_t> prefix(glb.begin(), glb.begin() + static_cast<long>(n));
    EXPECT_FALSE(load_error(prefix).empty()) << "prefix of " << n << " bytes was accepted";
    // Again with the header's length patched to match, so the chunk parsing is exercised too.
    if (n >= 12) {
      const auto length = static_cast<std::uint32_t>(n);
      std::memcpy(prefix.data() + 8, &length, 4);
      load_error(prefix);  // may load if only padding was cut; must not crash
    }
  }
}

TEST(Loader, EveryPrefixOfAValidGltfJsonIsRefusedCleanly) {
  const std::vector<std::uint8_t> json = to_bytes(small_scene_json());
  for (std::size_t n = 0; n + 1 < json.size(); ++n)
    EXPECT_FALSE(load_error({json.begin(), json.begin() + static_cast<long>(n)}).empty()) << n;
}

TEST(Loader, RandomByteFlipsNeverCrash) {
  const std::vector<std::uint8_t> glb = read_file(cornell_box_path());
  std::mt19937 random(12345);
  for (int trial = 0; trial < 400; ++trial) {
    std::vector<std::uint8_t> mutated = glb;
    for (int k = 0; k < 1 + trial % 8; ++k) mutated[random() % mutated.size()] = static_cast<std::uint8_t>(random());
    load_error(mutated);  // either loads or throws SceneError
  }
}

TEST(Loader, CorruptedTexturedScenesNeverCrash) {
  // Embedded images go through tinygltf's image path: truncate and flip bytes there too.
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0},
             b.add_material({.name = "textured", .texture_width = 2, .texture_height = 2,
                             .texture_srgb = {255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255}}));
  const std::vector<std::uint8_t> glb = b.glb();
  ASSERT_NO_THROW(load_scene(glb));
  std::mt19937 random(777);
  for (std::size_t n = 12; n < glb.size(); ++n) {
    std::vector<std::uint8_t> prefix(glb.begin(), glb.begin() + static_cast<long>(n));
    const auto length = static_cast<std::uint32_t>(n);
    std::memcpy(prefix.data() + 8, &length, 4);
    load_error(prefix);
  }
  for (int trial = 0; trial < 400; ++trial) {
    std::vector<std::uint8_t> mutated = glb;
    for (int k = 0; k < 1 + trial % 4; ++k) mutated[random() % mutated.size()] = static_cast<std::uint8_t>(random());
    load_error(mutated);
  }
}

// Inputs the fuzzer (tests/fuzz) found crashing the loader, kept so they never do again: each is
// refused with a SceneError naming what is wrong (the Debug + ASan CI build would catch a read
// out of bounds). Both .glb files: an image's bufferView reaching past its buffer, which
// tinygltf handed its image decoder unchecked (stb_image, then libpng, read past the buffer).
TEST(Loader, WhatTheFuzzerFoundIsRefusedCleanly) {
  const std::filesystem::path dir = std::filesystem::path(RADBAKE_SOURCE_DIR) / "tests" / "fuzz" / "regressions";
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(entry.path(), std::ios::binary);
    const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string error = load_error(bytes);
    EXPECT_FALSE(error.empty()) << entry.path().filename() << " loaded";
    std::printf("%s: %s\n", entry.path().filename().c_str(), error.c_str());
    ++files;
  }
  EXPECT_GE(files, 1);
  // A PNG texture still decodes to its colours (libpng; JPEGs go through libjpeg-turbo).
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0},
             b.add_material({.name = "textured", .texture_width = 2, .texture_height = 2,
                             .texture_srgb = {255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255}}));
  const Scene scene = load_scene(b.glb());
  ASSERT_EQ(scene.textures.size(), 1u);
  const Texture& t = scene.textures[0];
  ASSERT_EQ(t.width, 2);
  EXPECT_EQ(t.rgb[0], 1.0f);
  EXPECT_EQ(t.rgb[1], 0.0f);
  EXPECT_EQ(t.rgb[4], 1.0f);
  EXPECT_EQ(t.rgb[3 * 3 + 2], 1.0f);
}

TEST(Loader, RefusesExternalUris) {
  nlohmann::json j = small_scene_json();
  j["buffers"][0]["uri"] = "/etc/passwd";
  EXPECT_NE(load_error(to_bytes(j)).find("buffers[0].uri: external URI '/etc/passwd' refused"), std::string::npos)
      << load_error(to_bytes(j));
  // A request body is one file: the refusal says how to make one of a .gltf and its files.
  EXPECT_NE(load_error(to_bytes(j)).find("`radbake pack SCENE.gltf SCENE.glb`"), std::string::npos) << load_error(to_bytes(j));
  j = small_scene_json();
  j["images"] = nlohmann::json::array({{{"uri", "http://example.com/x.png"}}});
  EXPECT_NE(load_error(to_bytes(j)).find("images[0].uri: external URI"), std::string::npos) << load_error(to_bytes(j));
}

TEST(Loader, RefusesAccessorsOutsideTheirBufferView) {
  nlohmann::json j = small_scene_json();
  const int position = j["meshes"][0]["primitives"][0]["attributes"]["POSITION"];
  j["accessors"][position]["count"] = 1000;
  EXPECT_NE(load_error(to_bytes(j)).find("accessors[" + std::to_string(position) + "]"), std::string::npos)
      << load_error(to_bytes(j));
  // Offsets chosen so a 32-bit or unchecked 64-bit sum would wrap.
  j = small_scene_json();
  j["accessors"][position]["byteOffset"] = 4294967292u;
  EXPECT_FALSE(load_error(to_bytes(j)).empty());
  j = small_scene_json();
  const int view = j["accessors"][position]["bufferView"];
  j["bufferViews"][view]["byteLength"] = 1u << 30;
  EXPECT_NE(load_error(to_bytes(j)).find("bufferViews[" + std::to_string(view) + "]"), std::string::npos)
      << load_error(to_bytes(j));
  j = small_scene_json();
  j["meshes"][0]["primitives"][0]["indices"] = 99;
  EXPECT_FALSE(load_error(to_bytes(j)).empty());
}

TEST(Loader, RefusesIndicesPastTheVertices) {
  SceneBuilder b;
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {0, 1, 7}, b.add_material({}));
  const std::string error = load_error(b.glb());
  EXPECT_NE(error.find("meshes[0].primitives[0].indices: index 7"), std::string::npos) << error;
}

TEST(Loader, RefusesNonFinitePositionsNamingTheVertex) {
  SceneBuilder b;
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {0, std::nan(""), 0}}, {0, 1, 2}, b.add_material({}));
  const std::string error = load_error(b.glb());
  EXPECT_NE(error.find("meshes[0].primitives[0].attributes.POSITION: vertex 2 is not finite"), std::string::npos) << error;
}

TEST(Loader, SkipsNonTrianglePrimitivesWithAWarningAndCountsDegenerates) {
  nlohmann::json j = small_scene_json();
  nlohmann::json lines = j["meshes"][0]["primitives"][0];
  lines["mode"] = 1;
  j["meshes"][0]["primitives"].push_back(lines);
  // A degenerate triangle: repeat one index.
  SceneBuilder b;
  const int m = b.add_material({});
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {0, 1, 2, 0, 1, 1, 2, 2, 2}, m);
  const Scene degenerate = b.load();
  EXPECT_EQ(degenerate.triangles.size(), 1u);
  EXPECT_EQ(degenerate.report.degenerate_triangles, 2u);
  const Scene with_lines = load_scene(to_bytes(j));
  EXPECT_EQ(with_lines.report.skipped_primitives, 1u);
  ASSERT_FALSE(with_lines.report.warnings.empty());
  EXPECT_NE(with_lines.report.warnings[0].find("meshes[0].primitives[1]: mode 1 is not triangles"), std::string::npos);
}

TEST(Loader, NodeTransformsApplyAndMirroringKeepsFrontFaces) {
  nlohmann::json j = small_scene_json();
  j["nodes"][0]["scale"] = {1, 1, -1};  // mirror: the quad faces +z before, must still face +z after
  j["nodes"][0]["translation"] = {0, 0, 5};
  const Scene scene = load_scene(to_bytes(j));
  ASSERT_EQ(scene.triangles.size(), 2u);
  for (const Triangle& t : scene.triangles) {
    EXPECT_NEAR(t.normal().z, -1, 1e-12);  // a mirror in z flips the facing direction itself
    EXPECT_NEAR(t.position[0].z, 5, 1e-12);
    EXPECT_TRUE(t.flipped);
  }
  j = small_scene_json();
  j["nodes"][0]["children"] = {0};
  EXPECT_NE(load_error(to_bytes(j)).find("cycle"), std::string::npos);
}

TEST(Loader, ReadsPunctualLights) {
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, b.add_material({}));
  b.add_light({.type = "spot", .color = {1, 0.5, 0.25}, .intensity = 10, .position = {1, 2, 3}, .direction = {0, 0, 1},
               .inner_cone = 0.1, .outer_cone = 0.4});
  b.add_light({.type = "directional", .intensity = 2, .direction = {0, -1, 0}});
  const Scene scene = b.load();
  ASSERT_EQ(scene.lights.size(), 2u);
  EXPECT_EQ(scene.lights[0].type, Light::Type::spot);
  EXPECT_NEAR(scene.lights[0].intensity.y, 5, 1e-12);
  EXPECT_NEAR(scene.lights[0].position.z, 3, 1e-12);
  EXPECT_NEAR(scene.lights[0].direction.z, 1, 1e-9);
  EXPECT_NEAR(scene.lights[0].outer_cone, 0.4, 1e-12);
  EXPECT_EQ(scene.lights[1].type, Light::Type::directional);
  EXPECT_NEAR(scene.lights[1].direction.y, -1, 1e-9);
}

TEST(Loader, RefusesDeepNesting) {
  std::string deep = "{\"asset\":{\"version\":\"2.0\"},\"extras\":" + std::string(100000, '[') + std::string(100000, ']') + "}";
  EXPECT_NE(load_error(bytes_of(deep)).find("nested deeper"), std::string::npos);
}

// A textured quad's JSON with `transform` as the base colour texture's KHR_texture_transform.
nlohmann::json transformed_texture_scene(const nlohmann::json& transform) {
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0},
             b.add_material({.name = "textured", .texture_width = 2, .texture_height = 1, .texture_srgb = {188, 188, 188, 0, 0, 0}}));
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  j["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"] = transform;
  j["extensionsUsed"] = {"KHR_texture_transform"};
  return j;
}

TEST(Loader, ReadsTextureTransformsAsTheExtensionsExampleDoes) {
  // The extension's own example: "only the lower left quadrant of the source image, rotated
  // clockwise 90 degrees" (v points down the image).
  const Scene scene = load_scene(to_bytes(transformed_texture_scene({{"offset", {0, 1}}, {"rotation", 1.57079632679}, {"scale", {0.5, 0.5}}})));
  ASSERT_EQ(scene.materials.size(), 1u);
  const TextureRef& ref = scene.materials[0].base_color_texture;
  const auto expect_uv = [&](Vec2 uv, Vec2 expected) {
    const Vec2 got = ref.transformed(uv);
    EXPECT_NEAR(got.x, expected.x, 1e-9) << uv.x << ", " << uv.y;
    EXPECT_NEAR(got.y, expected.y, 1e-9) << uv.x << ", " << uv.y;
  };
  expect_uv({0, 0}, {0, 1});    // the image's lower left corner
  expect_uv({1, 0}, {0, 0.5});  // the quadrant's top left
  expect_uv({0, 1}, {0.5, 1});  // its lower right
  expect_uv({1, 1}, {0.5, 0.5});
  EXPECT_TRUE(scene.report.warnings.empty()) << scene.report.warnings[0];

  // texCoord in the extension overrides the textureInfo's; bad values are named.
  EXPECT_EQ(load_scene(to_bytes(transformed_texture_scene({{"texCoord", 1}}))).materials[0].base_color_texture.texcoord, 1);
  EXPECT_NE(load_error(to_bytes(transformed_texture_scene({{"scale", {1, 2, 3}}})))
                .find("materials[0].pbrMetallicRoughness.baseColorTexture.extensions.KHR_texture_transform.scale: needs 2 numbers"),
            std::string::npos);
  EXPECT_NE(load_error(to_bytes(transformed_texture_scene({{"rotation", "left"}}))).find("KHR_texture_transform.rotation: not a finite number"),
            std::string::npos);
  EXPECT_NE(load_error(to_bytes(transformed_texture_scene({{"texCoord", 3}}))).find("KHR_texture_transform.texCoord: TEXCOORD_3 is not supported"),
            std::string::npos);
}

TEST(Loader, NamesTheExtensionsItRefusesOrIgnores) {
  nlohmann::json j = small_scene_json();
  j["extensionsUsed"] = {"KHR_draco_mesh_compression"};
  j["extensionsRequired"] = {"KHR_draco_mesh_compression"};
  EXPECT_NE(load_error(to_bytes(j)).find("extensionsRequired: KHR_draco_mesh_compression is required by the file but not supported: "
                                          "its meshes are Draco-compressed"),
            std::string::npos)
      << load_error(to_bytes(j));
  j["extensionsUsed"] = j["extensionsRequired"] = {"EXT_made_up"};
  EXPECT_NE(load_error(to_bytes(j)).find("extensionsRequired: EXT_made_up is required by the file but not supported"), std::string::npos);

  // Used but not required: baked without them, each named once.
  j = small_scene_json();
  j["extensionsUsed"] = {"KHR_materials_clearcoat", "EXT_made_up", "KHR_lights_punctual"};
  j["animations"] = nlohmann::json::array({nlohmann::json::object()});
  j["skins"] = nlohmann::json::array({{{"joints", {0}}}});
  j["meshes"][0]["primitives"][0]["targets"] = nlohmann::json::array();
  const Scene scene = load_scene(to_bytes(j));
  std::string all;
  for (const std::string& w : scene.report.warnings) all += w + "\n";
  EXPECT_NE(all.find("extensionsUsed: KHR_materials_clearcoat ignored: a diffuse bake reads base colour and emission only"), std::string::npos) << all;
  EXPECT_NE(all.find("extensionsUsed: EXT_made_up ignored"), std::string::npos) << all;
  EXPECT_EQ(all.find("KHR_lights_punctual"), std::string::npos) << all;
  EXPECT_NE(all.find("skins: 1 skin(s) not applied"), std::string::npos) << all;
  EXPECT_NE(all.find("animations: 1 animation(s) not applied"), std::string::npos) << all;
  EXPECT_NE(all.find("meshes: 1 primitive(s) with morph targets baked in their base shape"), std::string::npos) << all;
}

TEST(Loader, ReadsQuantizedMeshes) {
  // As gltfpack writes them: 16-bit integer positions scaled back by the node, 8-bit normalized
  // UVs (KHR_mesh_quantization). A 1 m quad from (0, 0, 0) to (1000, 1000, 0) x 0.001.
  TempDir dir("radbake-quantized");
  std::vector<std::uint8_t> bin(32 + 16 + 8, 0);
  const std::uint16_t corners[4][3] = {{0, 0, 0}, {1000, 0, 0}, {1000, 1000, 0}, {0, 1000, 0}};
  for (int v = 0; v < 4; ++v) std::memcpy(&bin[v * 8], corners[v], 6);  // stride 8: attributes align to 4 bytes
  const std::uint8_t uvs[4][2] = {{0, 0}, {255, 0}, {255, 255}, {0, 255}};
  for (int v = 0; v < 4; ++v) std::memcpy(&bin[32 + v * 4], uvs[v], 2);
  const std::uint8_t indices[6] = {0, 1, 2, 0, 2, 3};
  std::memcpy(&bin[48], indices, 6);
  std::ofstream(dir.path() / "quad.bin", std::ios::binary).write(reinterpret_cast<const char*>(bin.data()), bin.size());
  nlohmann::json j = {
      {"asset", {{"version", "2.0"}}},
      {"extensionsUsed", {"KHR_mesh_quantization"}},
      {"extensionsRequired", {"KHR_mesh_quantization"}},
      {"scenes", {{{"nodes", {0}}}}},
      {"nodes", {{{"mesh", 0}, {"scale", {0.001, 0.001, 0.001}}}}},
      {"meshes", {{{"primitives", {{{"attributes", {{"POSITION", 0}, {"TEXCOORD_0", 1}}}, {"indices", 2}}}}}}},
      {"accessors",
       {{{"bufferView", 0}, {"componentType", 5123}, {"count", 4}, {"type", "VEC3"}, {"min", {0, 0, 0}}, {"max", {1000, 1000, 0}}},
        {{"bufferView", 1}, {"componentType", 5121}, {"normalized", true}, {"count", 4}, {"type", "VEC2"}},
        {{"bufferView", 2}, {"componentType", 5121}, {"count", 6}, {"type", "SCALAR"}}}},
      {"bufferViews",
       {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", 32}, {"byteStride", 8}},
        {{"buffer", 0}, {"byteOffset", 32}, {"byteLength", 16}, {"byteStride", 4}},
        {{"buffer", 0}, {"byteOffset", 48}, {"byteLength", 6}}}},
      {"buffers", {{{"uri", "quad.bin"}, {"byteLength", bin.size()}}}}};
  std::ofstream(dir.path() / "quad.gltf") << j.dump();
  const Scene scene = load_scene_file(dir.path() / "quad.gltf");
  ASSERT_EQ(scene.triangles.size(), 2u);
  EXPECT_NEAR(scene.triangles[0].area() + scene.triangles[1].area(), 1.0, 1e-12);
  EXPECT_NEAR(scene.triangles[0].position[1].x, 1.0, 1e-12);
  EXPECT_NEAR(scene.triangles[0].uv0[2].y, 1.0, 1e-12);
  for (const std::string& w : scene.report.warnings) EXPECT_EQ(w.find("KHR_mesh_quantization"), std::string::npos) << w;

  // Without the extension, integer positions stay refused, and the message says what allows them.
  j.erase("extensionsUsed");
  j.erase("extensionsRequired");
  std::ofstream(dir.path() / "quad.gltf") << j.dump();
  try {
    load_scene_file(dir.path() / "quad.gltf");
    ADD_FAILURE() << "integer positions without KHR_mesh_quantization were read";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("componentType must be FLOAT (integers need KHR_mesh_quantization"), std::string::npos) << e.what();
  }
}

TEST(Loader, ReadsSparseAccessors) {
  // A quad (0,0,0) (1,0,0) (1,1,0) (0,1,0) whose POSITION accessor names vertices 1, 2 and 3
  // anew by a sparse substitution, moving vertex 2 to (2, 3, 0); then the same accessor with no
  // base data at all, which glTF starts from zeros (vertex 0 is at the origin either way).
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, b.add_material({}));
  const nlohmann::json base = nlohmann::json::parse(b.gltf_json());
  TempDir dir("radbake-sparse");
  std::vector<std::uint8_t> bin(4 + 36, 0);
  bin[0] = 1, bin[1] = 2, bin[2] = 3;  // the indices, then the values from byte 4
  const float values[9] = {1, 0, 0, 2, 3, 0, 0, 1, 0};
  std::memcpy(&bin[4], values, sizeof(values));
  const auto write_bin = [&] {
    std::ofstream(dir.path() / "sparse.bin", std::ios::binary).write(reinterpret_cast<const char*>(bin.data()), bin.size());
  };
  write_bin();
  const auto with_sparse = [&](bool keep_base) {
    nlohmann::json j = base;
    j["buffers"].push_back({{"uri", "sparse.bin"}, {"byteLength", bin.size()}});
    const std::size_t views = j["bufferViews"].size(), buffer = j["buffers"].size() - 1;
    j["bufferViews"].push_back({{"buffer", buffer}, {"byteOffset", 0}, {"byteLength", 3}});
    j["bufferViews"].push_back({{"buffer", buffer}, {"byteOffset", 4}, {"byteLength", 36}});
    nlohmann::json& acc = j["accessors"][j["meshes"][0]["primitives"][0]["attributes"]["POSITION"].get<std::size_t>()];
    acc["sparse"] = {{"count", 3}, {"indices", {{"bufferView", views}, {"componentType", 5121}}}, {"values", {{"bufferView", views + 1}}}};
    if (!keep_base) acc.erase("bufferView");
    std::ofstream(dir.path() / "sparse.gltf") << j.dump();
    return load_scene_file(dir.path() / "sparse.gltf");
  };
  const auto has_vertex = [](const Scene& scene, Vec3 p) {
    for (const Triangle& t : scene.triangles)
      for (const Vec3& q : t.position)
        if (q.x == p.x && q.y == p.y && q.z == p.z) return true;
    return false;
  };
  for (bool keep_base : {true, false}) {
    const Scene scene = with_sparse(keep_base);
    ASSERT_EQ(scene.triangles.size(), 2u) << keep_base;
    EXPECT_TRUE(has_vertex(scene, {2, 3, 0})) << keep_base;
    EXPECT_FALSE(has_vertex(scene, {1, 1, 0})) << keep_base;
    EXPECT_TRUE(has_vertex(scene, {0, 0, 0})) << keep_base;
  }

  // Indices past the accessor's count, or not increasing, are named.
  for (const std::array<std::uint8_t, 3> bad : {std::array<std::uint8_t, 3>{1, 2, 9}, std::array<std::uint8_t, 3>{1, 3, 2}}) {
    std::copy(bad.begin(), bad.end(), bin.begin());
    write_bin();
    try {
      with_sparse(true);
      ADD_FAILURE() << "bad sparse indices were read";
    } catch (const SceneError& e) {
      EXPECT_NE(std::string(e.what()).find(".sparse.indices[2]: " + std::to_string(bad[2]) + " is not increasing or not below the accessor's count 4"),
                std::string::npos)
          << e.what();
    }
  }
}

// NORMAL (the shading normals, which decide where the lightmap's seams are stitched) is read in
// world space: a node's non-uniform scale turns it by the inverse transpose, as glTF says, and
// a wrong count is refused by name.
TEST(Loader, ShadingNormalsAreReadInWorldSpace) {
  SceneBuilder b;
  const double s = 1 / std::sqrt(2.0);
  b.add_mesh({{0, 0, 0}, {-1, 1, 0}, {0, 0, 1}}, {0, 1, 2}, b.add_material({}), {}, {}, {{s, s, 0}, {s, s, 0}, {s, s, 0}});
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  j["nodes"][0]["scale"] = {2, 1, 1};
  const Scene scene = load_scene(to_bytes(j));
  ASSERT_EQ(scene.triangles.size(), 1u);
  const Triangle& t = scene.triangles[0];
  ASSERT_TRUE(t.has_normals);
  const Vec3 expected = normalize(Vec3{0.5, 1, 0});  // diag(1/2, 1, 1) (1, 1, 0), normalised
  for (const Vec3& n : t.shading_normal) EXPECT_NEAR(length(n - expected), 0, 1e-6);
  EXPECT_NEAR(dot(t.normal(), expected), 1, 1e-6);  // the scaled face's own normal agrees
  EXPECT_FALSE(small_scene_json().dump().find("NORMAL") != std::string::npos);
  EXPECT_FALSE(load_scene(to_bytes(small_scene_json())).triangles[0].has_normals);

  const int accessor = j["meshes"][0]["primitives"][0]["attributes"]["NORMAL"];
  j["accessors"][accessor]["count"] = 2;
  EXPECT_NE(load_error(to_bytes(j)).find("attributes.NORMAL: count differs from POSITION"), std::string::npos) << load_error(to_bytes(j));
}

// EXT_meshopt_compression, as a real tool writes it: Debian's gltfpack (-c: positions and UVs
// quantized, KHR_mesh_quantization; -cc: normals octahedral-filtered too) over the Cornell box
// and a smooth sphere. The decoded scenes have the same triangles to the quantization's step, and
// a corrupted or inconsistent compressed view is refused by name, never read.
TEST(Loader, DecodesMeshoptCompressedFilesAsGltfpackWritesThem) {
  if (std::system("command -v gltfpack > /dev/null 2>&1") != 0) GTEST_SKIP() << "gltfpack is not installed (deploy/setup-debian.sh installs it)";
  const fs::path dir = fs::temp_directory_path() / ("radbake-meshopt-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  SceneBuilder b;
  b.add_sphere({0, 1, 0}, 0.5, 8, 16, b.add_material({}));
  {
    std::ofstream out(dir / "sphere.glb", std::ios::binary);
    const std::vector<std::uint8_t> glb = b.glb();
    out.write(reinterpret_cast<const char*>(glb.data()), static_cast<std::streamsize>(glb.size()));
  }
  for (const auto& [input, flags] : {std::pair{fs::path(cornell_box_path()), "-c"}, std::pair{dir / "sphere.glb", "-cc"}}) {
    const fs::path packed = dir / (input.stem().string() + flags + ".glb");
    const std::string command = "gltfpack -i " + input.string() + " -o " + packed.string() + " " + flags + " > /dev/null 2>&1";
    ASSERT_EQ(std::system(command.c_str()), 0) << command;
    const Scene original = load_scene_file(input), decoded = load_scene_file(packed);
    ASSERT_EQ(decoded.triangles.size(), original.triangles.size()) << packed;
    // gltfpack reorders triangles and their corners: match each by its centroid, to the 14-bit step.
    const double step = original.diagonal() / 16383 * 2;
    int matched = 0;
    for (const Triangle& t : decoded.triangles) {
      const Vec3 c = (t.position[0] + t.position[1] + t.position[2]) / 3.0;
      for (const Triangle& o : original.triangles)
        if (length((o.position[0] + o.position[1] + o.position[2]) / 3.0 - c) < step && dot(o.normal(), t.normal()) > 0.999) {
          ++matched;
          EXPECT_NEAR(t.area(), o.area(), 0.01 * o.area() + step * step);
          if (o.has_normals) {  // octahedral 8-bit normals (-cc) or 16-bit (-c) against the input's, corner by corner
            ASSERT_TRUE(t.has_normals);
            for (int k = 0; k < 3; ++k) {
              int nearest = 0;
              for (int m = 1; m < 3; ++m)
                if (length(o.position[m] - t.position[k]) < length(o.position[nearest] - t.position[k])) nearest = m;
              EXPECT_GT(dot(t.shading_normal[k], o.shading_normal[nearest]), 0.999);
            }
          }
          break;
        }
    }
    EXPECT_EQ(matched, static_cast<int>(original.triangles.size())) << packed;
  }

  // Hostile edits of the packed box: each refused naming the view, none read.
  const std::vector<std::uint8_t> glb = read_file((dir / "cornell_box-c.glb").string());
  std::uint32_t json_length;
  std::memcpy(&json_length, glb.data() + 12, 4);
  const nlohmann::json doc = nlohmann::json::parse(glb.begin() + 20, glb.begin() + 20 + json_length);
  const auto with = [&](const std::function<void(nlohmann::json&)>& edit, std::vector<std::uint8_t> bin_edit = {}) {
    nlohmann::json j = doc;
    edit(j);
    std::string text = j.dump();
    while (text.size() % 4) text.push_back(' ');
    std::vector<std::uint8_t> out(glb.begin(), glb.begin() + 12);
    const auto put = [&](std::uint32_t v) { for (int k = 0; k < 4; ++k) out.push_back(static_cast<std::uint8_t>(v >> (8 * k))); };
    put(static_cast<std::uint32_t>(text.size())), put(0x4E4F534Au);
    out.insert(out.end(), text.begin(), text.end());
    out.insert(out.end(), glb.begin() + 20 + json_length, glb.end());
    for (std::size_t k = 0; k < bin_edit.size(); ++k) out[out.size() - glb.size() + 20 + json_length + 8 + k] ^= bin_edit[k];
    const std::uint32_t total = static_cast<std::uint32_t>(out.size());
    std::memcpy(out.data() + 8, &total, 4);
    return load_error(out);
  };
  const auto view_of = [&](const char* mode) {
    for (std::size_t v = 0; v < doc["bufferViews"].size(); ++v)
      if (doc["bufferViews"][v].contains("extensions") && doc["bufferViews"][v]["extensions"]["EXT_meshopt_compression"]["mode"] == mode) return v;
    return std::size_t{0};
  };
  const std::size_t attributes = view_of("ATTRIBUTES"), triangles = view_of("TRIANGLES");
  const auto ext = [](nlohmann::json& j, std::size_t v) -> nlohmann::json& { return j["bufferViews"][v]["extensions"]["EXT_meshopt_compression"]; };
  const std::string where = "bufferViews[" + std::to_string(attributes) + "].extensions.EXT_meshopt_compression";
  EXPECT_NE(with([&](nlohmann::json& j) { ext(j, attributes)["byteStride"] = 6; }).find(where + ".byteStride"), std::string::npos);
  EXPECT_NE(with([&](nlohmann::json& j) { ext(j, attributes)["count"] = 1u << 30; }).find(where), std::string::npos);
  EXPECT_NE(with([&](nlohmann::json& j) { ext(j, attributes)["byteLength"] = 1u << 30; }).find("outside buffer"), std::string::npos);
  EXPECT_NE(with([&](nlohmann::json& j) { ext(j, attributes)["mode"] = "VERTICES"; }).find(where + ".mode"), std::string::npos);
  EXPECT_NE(with([&](nlohmann::json& j) { ext(j, attributes)["filter"] = "MADE_UP"; }).find(where + ".filter"), std::string::npos);
  EXPECT_NE(with([&](nlohmann::json& j) { ext(j, triangles)["count"] = ext(j, triangles)["count"].get<int>() - 1; }).find("multiple of 3"),
            std::string::npos);
  // Corrupted compressed bytes: refused as corrupt, or decoded to something the loader checks
  // like any geometry; never a crash (this runs under AddressSanitizer in CI).
  for (const int flip : {0x01, 0x80, 0xff}) {
    std::vector<std::uint8_t> damage(64, 0);
    for (std::size_t k = 0; k < damage.size(); k += 7) damage[k] = static_cast<std::uint8_t>(flip);
    (void)with([](nlohmann::json&) {}, damage);
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace radbake::test
