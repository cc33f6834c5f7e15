// The pipeline cache (BakerOptions::pipeline_cache_file, gpu::Context::pipeline_cache): what one
// baker compiled is on disk for the next, and data the device cannot use is never handed to it.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <unistd.h>
#include <vulkan/vulkan_core.h>

#include "bake_helpers.h"
#include "bake_session.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Never destroyed, like the shared validated context (tests/support/gpu_support.h): unloading the
// driver at exit would leave LeakSanitizer its internal allocations to report. Kept reachable
// from a static, so that LeakSanitizer does not report the bakers themselves.
Baker& new_baker(const fs::path& cache_file) {
  static auto* const kept = new std::vector<Baker*>;
  kept->push_back(new Baker({.device = "", .validation = true, .slots = 1, .pipeline_cache_file = cache_file.string()}));
  return *kept->back();
}

std::string joined(const std::vector<std::string>& lines) {
  std::string all;
  for (const std::string& line : lines) all += line + "\n";
  return all;
}

// One batch of the Cornell box: every pass's pipelines are built.
void bake_once(Baker& baker) {
  const auto session = baker.begin(0, load_scene_file(cornell_box_path()),
                                   parse_settings({"lightmap.resolution=32", "solver.patch_size=4", "solver.max_iterations=1"}));
  session->run({});
  for (const std::string& m : baker.take_validation_messages(0)) ADD_FAILURE() << "Vulkan validation: " << m;
}

TEST(PipelineCacheTest, WhatOneBakerCompiledIsKeptForTheNextAndForeignDataIsIgnored) {
  const fs::path dir = fs::temp_directory_path() / ("radbake_pipeline_cache_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path file = dir / "pipeline_cache.bin";

  // No file yet: the first baker says so, and its first bake writes one with this device's header.
  Baker& first = new_baker(file);
  EXPECT_NE(joined(first.startup_log()).find("none yet"), std::string::npos) << joined(first.startup_log());
  bake_once(first);
  ASSERT_TRUE(fs::exists(file));
  const std::string written = read_bytes(file);
  ASSERT_GE(written.size(), sizeof(VkPipelineCacheHeaderVersionOne));
  VkPipelineCacheHeaderVersionOne header{};
  std::memcpy(&header, written.data(), sizeof(header));
  EXPECT_EQ(header.headerVersion, VK_PIPELINE_CACHE_HEADER_VERSION_ONE);
  EXPECT_GE(header.headerSize, sizeof(header));

  // The next baker starts from it; baking the same passes adds nothing, so the file is not rewritten.
  Baker& second = new_baker(file);
  EXPECT_NE(joined(second.startup_log()).find(std::to_string(written.size()) + " bytes"), std::string::npos) << joined(second.startup_log());
  const auto written_at = fs::last_write_time(file);
  bake_once(second);
  EXPECT_EQ(read_bytes(file), written);
  EXPECT_EQ(fs::last_write_time(file), written_at);

  // Data that is no pipeline cache, or one from another device, is left out with the reason, and
  // the bake that follows replaces it with this device's.
  std::string foreign = written;
  foreign[8] ^= 0x5a;  // vendorID
  for (const auto& [bytes, reason] : std::vector<std::pair<std::string, std::string>>{
           {std::string(100, 'x'), "not a pipeline cache"}, {foreign, "made on another device"}, {"short", "shorter than"}}) {
    std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
    Baker& misled = new_baker(file);
    const std::string log = joined(misled.startup_log());
    EXPECT_NE(log.find("ignored: " + reason), std::string::npos) << log;
    bake_once(misled);
    EXPECT_EQ(read_bytes(file).substr(0, sizeof(header)), written.substr(0, sizeof(header))) << reason;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace radbake::test
