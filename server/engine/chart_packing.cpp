#include "chart_packing.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <unordered_map>

#include "elements.h"

namespace radbake {
namespace {

// Rows of bits, bit x of row y for texel (x, y).
class BitRows {
 public:
  BitRows(int width, int height) : width_(width), words_((width + 63) / 64), bits_(static_cast<std::size_t>(words_) * height, 0) {}
  int words() const { return words_; }
  const std::uint64_t* row(int y) const { return &bits_[static_cast<std::size_t>(y) * words_]; }
  void set(int x, int y) { bits_[static_cast<std::size_t>(y) * words_ + x / 64] |= std::uint64_t{1} << (x % 64); }
  bool test(int x, int y) const { return (row(y)[x / 64] >> (x % 64)) & 1; }

  // The 64 bits of row y from column x on (zero past the row's end).
  std::uint64_t window(int x, int y) const {
    const std::uint64_t* r = row(y);
    const int w = x / 64, s = x % 64;
    const std::uint64_t low = w < words_ ? r[w] >> s : 0;
    const std::uint64_t high = s != 0 && w + 1 < words_ ? r[w + 1] << (64 - s) : 0;
    return low | high;
  }

  // The highest set column of row y within [from, to], or -1.
  int highest(int y, int from, int to) const {
    const std::uint64_t* r = row(y);
    for (int w = to / 64; w >= from / 64; --w) {
      std::uint64_t bits = r[w];
      if (w == to / 64 && to % 64 != 63) bits &= (std::uint64_t{1} << (to % 64 + 1)) - 1;
      if (w == from / 64) bits &= ~std::uint64_t{0} << (from % 64);
      if (bits != 0) return w * 64 + 63 - std::countl_zero(bits);
    }
    return -1;
  }

 private:
  int width_, words_;
  std::vector<std::uint64_t> bits_;
};

// One turn of one chart at one density: the texels it covers, the texels its bilinear lookups
// read (its support, a superset), and the support grown by padding - 1.
struct Footprint {
  int width = 0, height = 0;                // of the grown mask, texels
  std::vector<std::pair<int, int>> texels;  // the support, in the grown mask's frame
  long covered = 0;                         // texels the chart's triangles cover
  int origin_x = 0, origin_y = 0;           // the chart's own texel (0, 0) in the frame
  BitRows grown{0, 0};
  // Per row of the grown mask: its first run of set columns [first, last], or first = -1, and
  // how many columns are set.
  std::vector<std::pair<int, int>> first_run;
  std::vector<int> row_count;
  std::uint64_t shape = 0;  // a hash of the grown mask: charts of one shape share a search's start
};

Footprint rasterise(const UvChart& chart, double density, bool turned, int padding) {
  const Vec2 extent = chart.hi - chart.lo;
  // Corners lie in [0.5, 0.5 + extent * density] (rounding is monotone), so these hold them.
  const int w = static_cast<int>(std::floor(0.5 + (turned ? extent.y : extent.x) * density)) + 1;
  const int h = static_cast<int>(std::floor(0.5 + (turned ? extent.x : extent.y) * density)) + 1;
  // The support reaches at most one texel past the covered ones: frame texel (x + 1, y + 1) is
  // the chart's texel (x, y).
  const int sw = w + 2, sh = h + 2;
  std::vector<std::uint8_t> covered(static_cast<std::size_t>(w) * h, 0), support(static_cast<std::size_t>(sw) * sh, 0);
  std::vector<Vec2> poly, scratch;
  for (const auto& corners : chart.corners) {
    std::array<Vec2, 3> p;
    for (int k = 0; k < 3; ++k) p[k] = chart_texel(chart, corners[k], density, turned);
    const auto in_w = [&](double v) { return std::clamp(static_cast<int>(std::floor(v)), 0, w - 1); };
    const auto in_h = [&](double v) { return std::clamp(static_cast<int>(std::floor(v)), 0, h - 1); };
    // A triangle without extent goes whole to the texel under its centroid (build_elements).
    const Vec2 centroid = (p[0] + p[1] + p[2]) * (1.0 / 3);
    covered[static_cast<std::size_t>(in_h(centroid.y)) * w + in_w(centroid.x)] = 1;
    const double min_x = std::min({p[0].x, p[1].x, p[2].x}), max_x = std::max({p[0].x, p[1].x, p[2].x});
    const double min_y = std::min({p[0].y, p[1].y, p[2].y}), max_y = std::max({p[0].y, p[1].y, p[2].y});
    const int x0 = in_w(min_x), x1 = in_w(max_x), y0 = in_h(min_y), y1 = in_h(max_y);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        std::uint8_t& c = covered[static_cast<std::size_t>(y) * w + x];
        if (c) continue;
        if (texel_inside(p, x, y)) {
          c = 1;
          continue;
        }
        poly.assign(p.begin(), p.end());
        clip_to_texel(poly, x, y, scratch);
        if (poly.size() >= 3) c = 1;  // a superset of the pieces with area
      }
    // Texels whose centres lie within one texel of the triangle, in the support's frame.
    const TexelSpan xs = lookup_reach(min_x, max_x, -1, w), ys = lookup_reach(min_y, max_y, -1, h);
    for (int y = ys.first; y <= ys.last; ++y)
      for (int x = xs.first; x <= xs.last; ++x) {
        std::uint8_t& s = support[static_cast<std::size_t>(y + 1) * sw + (x + 1)];
        if (!s && lookup_reads_texel(p, x, y)) s = 1;
      }
  }

  Footprint f;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (covered[static_cast<std::size_t>(y) * w + x]) {
        ++f.covered;
        support[static_cast<std::size_t>(y + 1) * sw + (x + 1)] = 1;  // already there: a covered texel's centre is in its triangle's reach
      }
  // The frame: the support's bounding box and padding - 1 around it (a chart's lookups never
  // reach below its texel 0, whose centre its UVs start on, and seldom past its last).
  int bx0 = sw, bx1 = -1, by0 = sh, by1 = -1;
  for (int y = 0; y < sh; ++y)
    for (int x = 0; x < sw; ++x)
      if (support[static_cast<std::size_t>(y) * sw + x]) bx0 = std::min(bx0, x), bx1 = std::max(bx1, x), by0 = std::min(by0, y), by1 = std::max(by1, y);
  const int grow = padding - 1;
  f.width = bx1 - bx0 + 1 + 2 * grow;
  f.height = by1 - by0 + 1 + 2 * grow;
  f.origin_x = 1 - bx0 + grow;
  f.origin_y = 1 - by0 + grow;
  // Grown by `grow` along rows, then along columns (a square of side 2 grow + 1).
  std::vector<std::uint8_t> along_rows(static_cast<std::size_t>(f.width) * (by1 - by0 + 1), 0);
  for (int y = by0; y <= by1; ++y)
    for (int x = bx0; x <= bx1; ++x)
      if (support[static_cast<std::size_t>(y) * sw + x]) {
        f.texels.push_back({x - bx0 + grow, y - by0 + grow});
        std::fill_n(&along_rows[static_cast<std::size_t>(y - by0) * f.width + (x - bx0)], 2 * grow + 1, 1);
      }
  f.grown = BitRows(f.width, f.height);
  for (int y = 0; y <= by1 - by0; ++y)
    for (int x = 0; x < f.width; ++x)
      if (along_rows[static_cast<std::size_t>(y) * f.width + x])
        for (int d = 0; d <= 2 * grow; ++d) f.grown.set(x, y + d);
  f.first_run.assign(f.height, {-1, -1});
  f.row_count.assign(f.height, 0);
  for (int y = 0; y < f.height; ++y) {
    for (int k = 0; k < f.grown.words(); ++k) f.row_count[y] += std::popcount(f.grown.row(y)[k]);
    int x = 0;
    while (x < f.width && !f.grown.test(x, y)) ++x;
    if (x == f.width) continue;
    int last = x;
    while (last + 1 < f.width && f.grown.test(last + 1, y)) ++last;
    f.first_run[y] = {x, last};
  }
  // FNV-1a over the size and the bits.
  f.shape = 14695981039346656037ull;
  const auto mix = [&](std::uint64_t v) { f.shape = (f.shape ^ v) * 1099511628211ull; };
  mix(static_cast<std::uint64_t>(f.width)), mix(static_cast<std::uint64_t>(f.height));
  for (int y = 0; y < f.height; ++y)
    for (int k = 0; k < f.grown.words(); ++k) mix(f.grown.row(y)[k]);
  return f;
}

// 0 when `f` at (x, y) meets nothing taken; else how far right the next position that might
// fit lies. Where a row's first run meets a taken texel, every position until that run has
// passed the texel meets it too.
int blocked(const BitRows& taken, const Footprint& f, int x, int y) {
  for (int r = 0; r < f.height; ++r) {
    const auto [first, last] = f.first_run[r];
    if (first < 0) continue;
    const int hit = taken.highest(y + r, x + first, x + last);
    if (hit >= 0) return hit - first + 1 - x;
  }
  for (int r = 0; r < f.height; ++r)
    for (int k = 0; k < f.grown.words(); ++k)
      if (taken.window(x + 64 * k, y + r) & f.grown.row(r)[k]) return 1;
  return 0;
}

struct Spot {
  int x = 0, y = 0;
  bool found = false;
};

// Where the next search for a footprint of one shape begins: texels are only ever taken, never
// freed, so no position before where the last search ended can have opened since. Most small
// charts are of a few shapes (every chart under a texel is one), and start far up the atlas.
struct SearchStart {
  int x = 0, y = 0;
};

// The lowest, then leftmost, position of `f` from `start` on whose top stays at or under
// `top_limit`; `start` moves to where the search ended. Rows with fewer free texels than a row
// of `f` needs are passed over without a look (`free_in_row`).
Spot lowest_spot(const BitRows& taken, const std::vector<int>& free_in_row, const Footprint& f, int resolution, int top_limit,
                 SearchStart& start) {
  const int last_y = std::min(resolution, top_limit) - f.height;
  for (int y = start.y; y <= last_y; ++y) {
    bool room = true;
    for (int r = 0; r < f.height && room; ++r) room = free_in_row[y + r] >= f.row_count[r];
    if (!room) continue;
    for (int x = y == start.y ? start.x : 0; x + f.width <= resolution;) {
      const int skip = blocked(taken, f, x, y);
      if (skip == 0) {
        start = {x, y};
        return {x, y, true};
      }
      x += skip;
    }
  }
  if (last_y >= start.y) start = {0, last_y + 1};
  return {};
}

}  // namespace

Vec2 chart_texel(const UvChart& chart, Vec2 corner, double density, bool turned) {
  if (turned) return {0.5 + (chart.hi.y - corner.y) * density, 0.5 + (corner.x - chart.lo.x) * density};
  return {0.5 + (corner.x - chart.lo.x) * density, 0.5 + (corner.y - chart.lo.y) * density};
}

std::optional<ChartPacking> pack_charts(const std::vector<UvChart>& charts, double density, int resolution, int padding,
                                        const SetupStop& stop) {
  std::vector<std::array<Footprint, 2>> footprints(charts.size());
  for (std::size_t c = 0; c < charts.size(); ++c) {
    stop.check();
    for (int turn = 0; turn < 2; ++turn) footprints[c][turn] = rasterise(charts[c], density, turn == 1, padding);
  }
  std::vector<int> order(charts.size());
  std::iota(order.begin(), order.end(), 0);
  const auto size_of = [&](int c) { return static_cast<long>(footprints[c][0].width) * footprints[c][0].height; };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return size_of(a) > size_of(b); });

  ChartPacking out;
  out.placement.resize(charts.size());
  BitRows taken(resolution, resolution), grown_taken(resolution, resolution);
  std::vector<int> free_in_row(resolution, resolution);
  std::unordered_map<std::uint64_t, SearchStart> starts;  // by shape
  for (int c : order) {
    stop.check();
    const Spot upright = lowest_spot(taken, free_in_row, footprints[c][0], resolution, resolution, starts[footprints[c][0].shape]);
    const int upright_top = upright.found ? upright.y + footprints[c][0].height : resolution + 1;
    // The turn only where it sits strictly lower.
    const Spot turned = lowest_spot(taken, free_in_row, footprints[c][1], resolution, upright_top - 1, starts[footprints[c][1].shape]);
    if (!upright.found && !turned.found) return std::nullopt;
    const bool turn = turned.found;
    const Spot spot = turn ? turned : upright;
    const Footprint& f = footprints[c][turn ? 1 : 0];
    out.placement[c] = {spot.x + f.origin_x, spot.y + f.origin_y, turn};
    for (const auto& [x, y] : f.texels) taken.set(spot.x + x, spot.y + y), --free_in_row[spot.y + y];
    for (int r = 0; r < f.height; ++r)
      for (int x = 0; x < f.width; ++x)
        if (f.grown.test(x, r) && !grown_taken.test(spot.x + x, spot.y + r)) grown_taken.set(spot.x + x, spot.y + r), ++out.taken_texels;
    out.covered_texels += f.covered;
  }
  return out;
}

}  // namespace radbake
