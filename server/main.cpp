// radbake-server: `bake` runs one bake in-process and writes its outputs.
#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>

#include "bake.h"

int main(int argc, char** argv) {
  CLI::App app{"radbake-server: lightmap baking by progressive radiosity"};
  app.require_subcommand(1);

  std::string scene_path, out_dir;
  std::vector<std::string> settings_kv;
  bool quiet = false;
  CLI::App* bake_cmd = app.add_subcommand("bake", "Bake one scene in-process (no network) and write its lightmaps");
  bake_cmd->add_option("scene", scene_path, "glTF 2.0 or GLB scene")->required();
  bake_cmd->add_option("--out", out_dir, "Output directory")->required();
  bake_cmd->add_option("--set", settings_kv, "Setting key=value (docs/settings.md); repeatable");
  bake_cmd->add_flag("--quiet", quiet, "No progress on stderr");

  CLI11_PARSE(app, argc, argv);

  try {
    const radbake::Settings settings = radbake::parse_settings(settings_kv);
    radbake::Scene scene = radbake::load_scene_file(scene_path);
    for (const std::string& w : scene.report.warnings) std::cerr << "warning: " << w << "\n";
    const bool tty = isatty(fileno(stderr));
    auto on_progress = [&](const radbake::SolverProgress& p) {
      if (!quiet && tty && (p.iteration % 16 == 0))
        std::fprintf(stderr, "\riteration %lld  residual %.3e  %.1f s   ", static_cast<long long>(p.iteration), p.residual,
                     p.elapsed_ms / 1000);
      return true;
    };
    radbake::BakeResult result = radbake::bake(std::move(scene), settings, on_progress);
    radbake::write_outputs(result, out_dir);
    if (!quiet) {
      if (tty) std::fprintf(stderr, "\n");
      std::fprintf(stderr, "%s after %lld iterations (residual %.3e), %zu texels, %.1f s; wrote %s\n",
                   radbake::to_string(result.solution.stop_reason), static_cast<long long>(result.solution.last.iteration),
                   result.solution.last.residual, result.elements.size(),
                   (result.timings.atlas_ms + result.timings.elements_ms + result.timings.solve_ms) / 1000, out_dir.c_str());
    }
    return 0;
  } catch (const radbake::SettingsError& e) {
    std::cerr << "error: setting " << e.what() << "\n";
  } catch (const radbake::SceneError& e) {
    std::cerr << "error: scene " << e.what() << "\n";
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
  }
  return 1;
}
