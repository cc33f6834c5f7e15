// Packing generated charts (uv_charts.h) into the square lightmap by the texels they cover, not
// by their bounding rectangles: a curved chart's outline is far from its rectangle, and the
// texels a chart leaves empty are where smaller charts go.
//
// At a given density every chart is rasterised the way build_elements will (each triangle
// clipped against each texel it overlaps, elements.h), in both of its quarter turns; the mask is
// grown by `padding` texels in every direction (diagonals too) and placed where the grown mask
// meets no texel of a chart already placed, so two charts always keep `padding` empty texels
// between them and the atlas's edge. Charts go largest first, each at the lowest position (then
// leftmost) of whichever turn keeps its top lower.
#pragma once

#include <optional>
#include <vector>

#include "math.h"
#include "setup_stop.h"
#include "uv_charts.h"

namespace radbake {

struct ChartPlacement {
  int x = 0, y = 0;     // atlas texel of the chart's own texel (0, 0)
  bool turned = false;  // turned a quarter counter-clockwise
};

struct ChartPacking {
  std::vector<ChartPlacement> placement;  // per chart
  long covered_texels = 0;                // texels the charts' triangles touch
  long taken_texels = 0;                  // those and the padding around them
};

// Where `corner` (metres, in the chart's plane) of `chart` lies in the chart's own texel grid at
// `density` texels per metre: its extent's low corner half a texel in from (0, 0).
Vec2 chart_texel(const UvChart& chart, Vec2 corner, double density, bool turned);

// The placements, or nothing when the charts do not fit a `resolution`^2 atlas. `stop` is asked
// per chart.
std::optional<ChartPacking> pack_charts(const std::vector<UvChart>& charts, double density, int resolution, int padding,
                                        const SetupStop& stop = {});

}  // namespace radbake
