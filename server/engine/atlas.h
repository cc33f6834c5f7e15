// The lightmap atlas: where every triangle lies in the square lightmap.
//
// If every triangle has TEXCOORD_1 it is used as the atlas (one shared [0,1]^2 layout).
// Otherwise charts are generated (uv_charts.h: grown within lightmap.chart_angle_deg of their
// average normal, small ones joined, flat ones projected and curved ones flattened by LSCM),
// laid out at lightmap.texels_per_meter (or the densest that fits) and packed by the texels their
// bilinear lookups read, kept apart by lightmap.padding (chart_packing.h).
#pragma once

#include <array>
#include <vector>

#include "math.h"
#include "scene.h"
#include "settings.h"
#include "setup_stop.h"

namespace radbake {

// Each triangle's texels per square metre against the atlas's mean, area-weighted over the surface.
struct AtlasStretch {
  double within_half_to_double = 0;  // fraction of the surface within [0.5, 2] of the mean
  double p05 = 0, p50 = 0, p95 = 0;
};

struct Atlas {
  int resolution = 0;            // width = height, texels
  bool generated = false;        // false: the scene's TEXCOORD_1
  double texels_per_meter = 0;   // generated atlases: the density used
  int chart_count = 0;
  int curved_charts = 0;         // generated charts flattened by LSCM (uv_charts.h), not projected
  AtlasStretch stretch;
  std::vector<std::array<Vec2, 3>> uv;  // per scene triangle, atlas UV in [0,1]^2
  std::vector<int> chart;               // per scene triangle
  double used_fraction = 0;             // generated: texels the charts' lookups and padding take / atlas area
  std::vector<std::string> warnings;    // for report.json and the client: what was decided about the UVs
};

// The atlas comes from the scene's TEXCOORD_1 or is generated (lightmap.uv):
//   auto: TEXCOORD_1 where every triangle has one and no mesh is drawn by two nodes (instances
//         would share its texels, and with them one average of their light), else generated,
//         with a warning where instancing decided it;
//   texcoord1: the scene's TEXCOORD_1 (every triangle must have one), instances sharing texels
//         with a warning; generate: always generated.
// Throws SettingsError (naming the key) when an explicit density cannot fit the resolution, or
// texcoord1 is asked of a scene that lacks it; SetupCancelled when `stop` says so (per packing
// tried).
Atlas build_atlas(const Scene& scene, const Settings& settings, const SetupStop& stop = {});

}  // namespace radbake
