// Packing generated charts (uv_charts.h) into the square lightmap by the texels they cover, not
// by their bounding rectangles: a curved chart's outline is far from its rectangle, and the
// texels a chart leaves empty are where smaller charts go.
//
// At a given density every chart is rasterised the way build_elements will (each triangle
// clipped against each texel it overlaps, elements.h), in both of its quarter turns. What a
// chart must keep to itself is its support: the texels its bilinear lookups read, those whose
// centres lie within a texel of its UVs along both axes (lookup_reads_texel), a superset of
// the texels it covers. The support is grown by `padding` - 1 texels in every direction and
// placed where it meets no support of a chart already placed and stays inside the atlas; so at
// padding 1 no lookup on one chart reads a texel of another (the dilation fills each support
// from its own chart, outputs.cpp), and each further texel of padding puts an empty ring between
// supports (for mipmaps or block compression). Two charts' covered texels may touch where
// neither's lookups reach past its edge texels' centres. Charts go largest first, each at the
// lowest position (then leftmost) of whichever turn keeps its top lower.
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
  long taken_texels = 0;                  // their supports, grown by the padding - 1
};

// Where `corner` (metres, in the chart's plane) of `chart` lies in the chart's own texel grid at
// `density` texels per metre: its extent's low corner half a texel in from (0, 0).
Vec2 chart_texel(const UvChart& chart, Vec2 corner, double density, bool turned);

// The placements, or nothing when the charts do not fit a `resolution`^2 atlas. `stop` is asked
// per chart.
std::optional<ChartPacking> pack_charts(const std::vector<UvChart>& charts, double density, int resolution, int padding,
                                        const SetupStop& stop = {});

}  // namespace radbake
