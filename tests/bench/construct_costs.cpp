// radbake_construct_costs: what single GLSL constructs cost on the Vulkan device (lavapipe by
// default), so that a pass is designed against measured costs rather than guesses. Each construct
// of tests/bench/costs/construct_costs.comp runs `iterations` times in each of `invocations`
// invocations (the Cornell box's receivers at 256^2: 46,976), chained through one accumulator;
// the table gives the best of `repeats` dispatches, in ns per invocation and iteration, and the
// same less the baseline (a multiply-add). Compiles the kernels with glslangValidator at run time.
// docs/performance.md "What lavapipe's constructs cost" quotes it.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "gpu/context.h"
#include "gpu/descriptors.h"

namespace {

using radbake::gpu::Buffer;
using radbake::gpu::Context;
using radbake::gpu::DescriptorSet;

struct Construct {
  int number;  // CONSTRUCT in the kernel
  const char* what;
};

// The kernel's constructs, in its order. 10 to 12 loop over a batch of 32 slots instead, and
// their figures are per invocation and slot. 13 to 15 write a 16 MiB map of 64-bit pixels
// (all ones before each dispatch, so every atomicMin stores). 16 to 18 write and read the 16 MiB
// of 3 to 5 as storage texel buffers.
constexpr Construct kConstructs[] = {
    {0, "baseline: one dependent multiply-add"},
    {1, "uniform block, vec4 at a loop index (lavapipe reads it lane by lane)"},
    {2, "uniform block, vec4 at a constant index (one load for all lanes)"},
    {3, "storage buffer, float at an index per invocation"},
    {4, "storage buffer, vec4 at an index per invocation"},
    {5, "storage buffer, float stored at consecutive indices"},
    {6, "the same store behind a test no invocation passes"},
    {7, "subgroupBroadcast of a float"},
    {8, "subgroupAdd of a float"},
    {9, "shared memory, float at an index per invocation"},
    {10, "an 8-vec4 record per slot of a loop: read field by field"},
    {11, "the same record at a constant slot"},
    {12, "the same record, one vec4 per invocation and subgroupBroadcast"},
    {13, "64-bit atomicMin, consecutive pixels (as the visibility maps are written)"},
    {14, "the same behind a read of the pixel that always passes"},
    {15, "a plain 64-bit store to the same pixels"},
    {16, "storage texel buffer, float stored at consecutive indices (as 5)"},
    {17, "storage texel buffer, float at an index per invocation (as 3)"},
    {18, "storage texel buffer, vec4 at an index per invocation (as 4)"},
};

std::vector<std::uint32_t> compile(const std::string& glslang, const std::string& source, int construct) {
  const std::filesystem::path spv = std::filesystem::temp_directory_path() / ("radbake_construct_" + std::to_string(construct) + ".spv");
  const std::string command = glslang + " --quiet --target-env vulkan1.1 -S comp -DCONSTRUCT=" + std::to_string(construct) + " -o " +
                              spv.string() + " " + source;
  if (std::system(command.c_str()) != 0) throw std::runtime_error("failed: " + command);
  std::ifstream in(spv, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
  std::vector<std::uint32_t> words(bytes.size() / 4);
  std::memcpy(words.data(), bytes.data(), words.size() * 4);
  std::filesystem::remove(spv);
  return words;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Cost of single GLSL constructs on the Vulkan device"};
  std::string glslang = "glslangValidator", source = RADBAKE_SOURCE_DIR "/tests/bench/costs/construct_costs.comp", device;
  std::uint32_t iterations = 256, invocations = 46976;
  int repeats = 7;
  app.add_option("--glslang", glslang, "glslangValidator to compile the kernels with");
  app.add_option("--source", source, "the kernels");
  app.add_option("--device", device, "device name substring or index (default: as the daemon chooses)");
  app.add_option("--iterations", iterations, "iterations per invocation (a multiple of 32)");
  app.add_option("--invocations", invocations, "invocations (a multiple of 64)");
  app.add_option("--repeats", repeats, "dispatches timed per construct (the best counts; a first one warms up)");
  CLI11_PARSE(app, argc, argv);
  invocations = std::max(64u, invocations / 64 * 64);
  iterations = std::max(32u, iterations / 32 * 32);

  const Context context(radbake::gpu::ContextOptions{.device = device});
  const Buffer table = context.create_buffer(256 * 16, vk::BufferUsageFlagBits::eUniformBuffer);
  const Buffer scattered = context.create_buffer(std::size_t{1} << 24);
  const Buffer results = context.create_buffer(std::size_t{invocations} * 16);
  const std::vector<float> ones(256 * 4, 1.0f);
  context.upload(table, std::span<const float>(ones));
  context.fill(scattered, 0x3f800000u);  // 1.0f
  context.fill(results, 0x3f800000u);

  std::printf("Device: %s; %u invocations x %u iterations, best of %d dispatches.\n\n", context.device_name().c_str(),
              invocations, iterations, repeats);
  std::printf("| construct | ns per invocation and iteration | above the baseline |\n|---|---|---|\n");
  double baseline = 0;
  for (const Construct& construct : kConstructs) {
    const std::vector<std::uint32_t> spirv = compile(glslang, source, construct.number);
    const DescriptorSet set(context, "construct_costs", {{vk::ShaderStageFlagBits::eCompute, spirv}});
    set.write_buffer(0, table);
    set.write_buffer(1, scattered);
    set.write_buffer(2, results);
    if (construct.number >= 16) set.write_buffer(3, scattered);
    const vk::PipelineLayout layout = radbake::gpu::make_pipeline_layout(context, set, vk::ShaderStageFlagBits::eCompute, 16);
    const vk::Pipeline pipeline = radbake::gpu::make_compute_pipeline(context, layout, spirv);
    double best = 1e30;
    for (int repeat = 0; repeat <= repeats; ++repeat) {
      if (construct.number >= 13) context.fill(scattered, 0xffffffffu);  // an empty map, outside the timing
      const auto start = std::chrono::steady_clock::now();
      context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
        cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline);
        cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, layout, 0, set.set(), nullptr);
        const std::uint32_t push[4] = {iterations, 3, 0, 0};
        cmd.pushConstants<std::uint32_t>(layout, vk::ShaderStageFlagBits::eCompute, 0, push);
        cmd.dispatch(invocations / 64, 1, 1);
      });
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (repeat > 0) best = std::min(best, seconds);  // the first warms caches up
    }
    const double ns = best * 1e9 / (double(invocations) * iterations);
    if (construct.number == 0) baseline = ns;
    std::printf("| %d. %s | %.2f | %+.2f |\n", construct.number, construct.what, ns, ns - baseline);
  }
}
