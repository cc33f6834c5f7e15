// radbake_atlas: the generated atlas of each scene, without baking it: charts, curved charts,
// texel density, how much of the atlas the charts cover and take with their padding, stretch,
// triangles clipped at the atlas's edge, and the time the atlas took.
//   radbake_atlas SCENE... [--set k=v ...]
// lightmap.uv=generate unless --set says otherwise.
#include <algorithm>
#include <chrono>
#include <cstdio>

#include <CLI/CLI.hpp>

#include "atlas.h"
#include "elements.h"

int main(int argc, char** argv) {
  CLI::App app{"radbake_atlas: a scene's generated lightmap atlas, measured"};
  std::vector<std::string> scenes, sets;
  app.add_option("scenes", scenes, "GLB or .gltf files")->required();
  app.add_option("--set", sets, "settings, k=v");
  CLI11_PARSE(app, argc, argv);
  sets.insert(sets.begin(), "lightmap.uv=generate");
  const radbake::Settings settings = radbake::parse_settings(sets);
  for (const std::string& path : scenes) {
    const radbake::Scene scene = radbake::load_scene_file(path);
    const auto start = std::chrono::steady_clock::now();
    const radbake::Atlas atlas = radbake::build_atlas(scene, settings);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const radbake::Elements elements = radbake::build_elements(scene, atlas);
    const double texels = static_cast<double>(atlas.resolution) * atlas.resolution;
    std::printf("%s: %zu triangles, %d^2, %d charts (%d curved), %.4g texels/m, covered %.3f, taken %.3f, stretch within [0.5, 2] %.3f "
                "(p05 %.3f p50 %.3f p95 %.3f), %zu clipped triangles, atlas %.2f s\n",
                path.c_str(), scene.triangles.size(), atlas.resolution, atlas.chart_count, atlas.curved_charts, atlas.texels_per_meter,
                static_cast<double>(elements.size() - elements.back_count()) / texels, atlas.used_fraction, atlas.stretch.within_half_to_double,
                atlas.stretch.p05, atlas.stretch.p50, atlas.stretch.p95, elements.clipped_triangles, seconds);
    // Charts by the texels they cover: small charts are what padding costs most.
    std::vector<int> texels_of(static_cast<std::size_t>(atlas.chart_count), 0);
    for (std::size_t i = 0; i < elements.size(); ++i)
      if (!elements.back[i]) ++texels_of[elements.chart[i]];
    const int bounds[] = {1, 4, 16, 64, 256, 1 << 30};
    int below = 0;
    std::printf("  charts covering at most");
    for (const int bound : bounds) {
      const int count = static_cast<int>(std::count_if(texels_of.begin(), texels_of.end(), [&](int t) { return t <= bound; }));
      std::printf(" %s: %d%s", bound == (1 << 30) ? "more" : std::to_string(bound).c_str(), count - below, bound == (1 << 30) ? "\n" : ",");
      below = count;
    }
  }
}
