// radbake_atrium: builds "the atrium", a large architectural test scene, in code and writes it as
// GLB with its own lightmap UVs (TEXCOORD_1). The Cornell box and the unit scenes have tens of
// triangles and a handful of charts; this one has about 140k triangles and 900 charts at the
// default detail, the size of a real interior, for the loader, the atlas from TEXCOORD_1, the
// element build and the solvers at scale:
//   radbake_atrium [--out atrium.glb] [--detail 1] [--atlas 512] [--sun 4] [--lamp 250]
//   radbake-server bake atrium.glb --out DIR --set lightmap.resolution=512 --set quality=draft
// (--atlas and lightmap.resolution must agree: the charts' padding is counted in its texels).
// The hall is 30 x 20 x 12 m with a square skylight in its ceiling; a two-storey ring of round
// columns carries semicircular arches and a gallery with a balustrade; five boxes stand on the
// floor. A sun shines in through the skylight and three lamps hang under the gallery.
//
// The tool checks its own work before it writes anything: every solid closed and facing outward,
// every chart inside its own rectangle of the atlas and no texel touched by two charts, no UV
// triangle mirrored or degenerate, and the engine's loader reading the file back without a
// warning. It prints the triangle and chart counts and the texels the charts cover (what the
// bake will have as elements), and exits 1, writing nothing, if a check fails.
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <functional>
#include <numeric>
#include <string>
#include <unordered_map>
#include <vector>

#include <CLI/CLI.hpp>

#include "atlas.h"
#include "elements.h"
#include "gltf_builder.h"
#include "settings.h"

namespace radbake::bench {
namespace {

// ---- Dimensions, metres. y is up, the floor is y = 0 and the hall is centred on x = z = 0. ----
constexpr double kHalfX = 15, kHalfZ = 10, kHeight = 12;  // the hall: 30 x 20 x 12 m
constexpr double kSkylight = 4;  // half-width of the square opening in the middle of the ceiling
constexpr double kWell = 0.6;    // the opening's reveal above the ceiling, as deep as a roof
// The colonnade: round columns every kBay on the rectangle |x| = kRingX, |z| = kRingZ (7 on each
// long side, 4 on each short one, 18 in the ring), on two storeys. Each column carries a square
// impost block, and semicircular arches spring from the imposts to the next column, their crowns
// touching the gallery slab (ground storey) or the ceiling (upper storey).
constexpr double kRingX = 12, kRingZ = 6, kBay = 4;
constexpr double kColumnRadius = 0.25;
constexpr double kPier = 0.3;             // an arch's thickness, outer minus inner radius; the impost's half-width
constexpr double kArchDepth = 2 * kPier;  // across the arcade: square imposts, so both arches at a corner fit one
constexpr double kImpost = 0.3;           // the impost block's height
// The gallery: a slab from the walls to kOverhang beyond the arches' inner faces.
constexpr double kSlabBottom = 6, kSlabTop = 6.4, kOverhang = 0.1;
constexpr double kHoleX = kRingX - kArchDepth / 2 - kOverhang, kHoleZ = kRingZ - kArchDepth / 2 - kOverhang;
// The balustrade on the gallery, along the colonnade between the upper columns: a handrail on
// square balusters.
constexpr double kRailTop = kSlabTop + 1, kRailHeight = 0.1, kRailHalfWidth = 0.06;
constexpr double kBalusterHalf = 0.03, kBalusterPitch = 0.2;
// Each storey: the floor its columns stand on and the height its arches spring from, so that a
// full bay's arch (radius kBay / 2) just reaches the slab or the ceiling above.
struct Storey {
  double floor, spring;
};
constexpr Storey kStoreys[] = {{0, kSlabBottom - kBay / 2}, {kSlabTop, kHeight - kBay / 2}};

constexpr int kPadding = 2;  // empty texels between charts' rectangles, and round the atlas's border

// Reflectances within 0.3 to 0.8 (a real interior's), one coloured wall for colour bleeding.
enum MaterialId { kFloor, kPlaster, kRedPlaster, kCeiling, kStone, kIron, kCrate };
const test::MaterialSpec kMaterials[] = {
    {.name = "floor", .base_color = {0.45, 0.45, 0.45}},      {.name = "plaster", .base_color = {0.7, 0.7, 0.7}},
    {.name = "red plaster", .base_color = {0.75, 0.35, 0.3}}, {.name = "ceiling", .base_color = {0.8, 0.8, 0.8}},
    {.name = "stone", .base_color = {0.6, 0.6, 0.6}},         {.name = "iron", .base_color = {0.3, 0.3, 0.3}},
    {.name = "crate", .base_color = {0.5, 0.5, 0.5}},
};

// One lightmap chart: its own vertices (a vertex on the border of two charts is in both, with a
// UV in each), its UVs first in metres on the surface unrolled (`local`), then in the atlas.
struct Chart {
  int material = 0;
  int solid = -1;  // the closed solid it bounds, or -1: the hall's shell and the gallery slab
  std::vector<Vec3> position;
  std::vector<Vec2> local;     // metres: the unrolled surface, at most a little stretched
  std::vector<Vec2> lightmap;  // [0,1]^2, once laid out
  std::vector<std::uint32_t> index;
};

// Interpolation that returns the ends exactly: vertices that two faces share must be the same
// doubles in both, or the solids would not close.
double lerp(double a, double b, int k, int n) { return k == 0 ? a : k == n ? b : a + (b - a) * k / n; }

// The lines a face is cut along on one axis (world coordinates between lo and hi).
using Lines = std::function<std::vector<double>(int axis, double lo, double hi)>;

// Lines on a world grid, (k + offset) step, plus the breaks (per axis) where a face meets another
// part-way: faces that meet along an edge cut it at the same points, so they share every vertex
// on it (no T-junctions and no hairline cracks for light to pass). A grid line closer than a
// quarter step to an end or a break is left out (no sliver rows).
Lines grid_lines(double step, double offset, std::array<std::vector<double>, 3> breaks) {
  return [step, offset, breaks](int axis, double lo, double hi) {
    std::vector<double> out = {lo, hi};
    for (double b : breaks[static_cast<std::size_t>(axis)])
      if (b > lo && b < hi) out.push_back(b);
    const std::vector<double> fixed = out;
    for (int k = static_cast<int>(std::ceil(lo / step - offset)); (k + offset) * step < hi; ++k) {
      const double x = (k + offset) * step;
      if (std::none_of(fixed.begin(), fixed.end(), [&](double f) { return std::abs(x - f) < step / 4; })) out.push_back(x);
    }
    std::sort(out.begin(), out.end());
    return out;
  };
}

// A box's own lines: its faces are cut evenly into cells a little under `step`, never exactly
// the world grid's, so that a box standing on the floor shares no edge with the floor (an edge of
// three or four triangles, where the engine's chart finder, which joins triangles only across
// edges of two, would cut the floor's chart up).
Lines even_lines(double step) {
  return [step](int, double lo, double hi) {
    const int n = static_cast<int>(std::floor((hi - lo) / step + 1e-9)) + 1;
    std::vector<double> out;
    for (int k = 0; k <= n; ++k) out.push_back(lerp(lo, hi, k, n));
    return out;
  };
}

// A grid of ni x nj quads in one chart from a position and a local UV per grid point; the front
// face is cross(P(i+1, j) - P(i, j), P(i, j+1) - P(i, j)), so each caller orders its parameters to
// face outward, and UV axes that follow i and j keep the chart unmirrored.
template <typename Position, typename Uv>
void add_grid(Chart& c, int ni, int nj, Position position, Uv uv) {
  const auto base = static_cast<std::uint32_t>(c.position.size());
  for (int j = 0; j <= nj; ++j)
    for (int i = 0; i <= ni; ++i) {
      c.position.push_back(position(i, j));
      c.local.push_back(uv(i, j));
    }
  const auto row = static_cast<std::uint32_t>(ni + 1);
  for (int j = 0; j < nj; ++j)
    for (int i = 0; i < ni; ++i) {
      const std::uint32_t a = base + static_cast<std::uint32_t>(j) * row + static_cast<std::uint32_t>(i);
      c.index.insert(c.index.end(), {a, a + 1, a + row + 1, a, a + row + 1, a + row});
    }
}

class Atrium {
 public:
  explicit Atrium(double detail)
      : step_(0.5 / detail),
        around_(4 * std::max(2, static_cast<int>(std::lround(16 * detail)))),  // a multiple of 4: see balustrade()
        up_(std::max(1, static_cast<int>(std::lround(16 * detail)))),
        arc_(std::max(4, static_cast<int>(std::lround(48 * detail)))),
        across_(std::max(2, static_cast<int>(std::lround(2 * detail)))),
        // The hall's faces meet at the skylight's edges; the slab's at its hole's edges, and on a
        // grid half a step off the hall's, so that its edges against the walls never coincide
        // with the walls' edges (edges of three triangles).
        hall_lines_(grid_lines(step_, 0, {{{-kSkylight, kSkylight}, {}, {-kSkylight, kSkylight}}})),
        slab_lines_(grid_lines(step_, 0.5, {{{-kHoleX, kHoleX}, {}, {-kHoleZ, kHoleZ}}})),
        box_lines_(even_lines(step_)),
        // The imposts uncut: the arches' feet on them are cut in two or more each way, so no
        // edge of a foot is an edge of its impost.
        whole_lines_([](int, double lo, double hi) { return std::vector<double>{lo, hi}; }) {
    hall();
    gallery_slab();
    for (const Storey& storey : kStoreys) colonnade(storey);
    balustrade();
    // Boxes on the floor: two in the sun's patch (shadows), a plinth and a bench in the court,
    // one under the gallery.
    box({4.5, 0, -1.55}, {5.7, 1.05, -0.35}, kCrate, box_lines_);
    box({7.6, 0, 1.05}, {8.4, 2.2, 1.85}, kCrate, box_lines_);
    box({-0.75, 0, -0.75}, {0.75, 0.8, 0.75}, kStone, box_lines_);
    box({-6.5, 0, -0.4}, {-3.5, 0.45, 0.4}, kCrate, box_lines_);
    box({-9.05, 0, 7.15}, {-7.85, 1.2, 8.35}, kCrate, box_lines_);
  }

  std::vector<Chart> charts;
  int solids = 0, column_count = 0;
  std::size_t column_triangles = 0;

 private:
  double step_;
  int around_, up_, arc_, across_;
  Lines hall_lines_, slab_lines_, box_lines_, whole_lines_;

  Chart& new_chart(int material, int solid) {
    charts.push_back({});
    charts.back().material = material, charts.back().solid = solid;
    return charts.back();
  }

  // One flat, axis-aligned rectangle as one chart: the plane `axis` = at, spanning lo to hi on
  // the other two axes, facing +axis or -axis.
  void rect(const Lines& lines, int axis, bool facing_positive, double at, Vec3 lo, Vec3 hi, int material, int solid) {
    const int ua = facing_positive ? (axis + 1) % 3 : (axis + 2) % 3;  // cross(e[ua], e[va]) = +-e[axis]
    const int va = facing_positive ? (axis + 2) % 3 : (axis + 1) % 3;
    const std::vector<double> lu = lines(ua, lo[ua], hi[ua]), lv = lines(va, lo[va], hi[va]);
    Chart& c = new_chart(material, solid);
    add_grid(
        c, static_cast<int>(lu.size()) - 1, static_cast<int>(lv.size()) - 1,
        [&](int i, int j) {
          Vec3 p;
          p[axis] = at, p[ua] = lu[static_cast<std::size_t>(i)], p[va] = lv[static_cast<std::size_t>(j)];
          return p;
        },
        [&](int i, int j) { return Vec2{lu[static_cast<std::size_t>(i)] - lu[0], lv[static_cast<std::size_t>(j)] - lv[0]}; });
  }

  // A closed box, facing outward, one chart per face.
  void box(Vec3 lo, Vec3 hi, int material, const Lines& lines) {
    const int solid = solids++;
    for (int axis = 0; axis < 3; ++axis) {
      rect(lines, axis, false, lo[axis], lo, hi, material, solid);
      rect(lines, axis, true, hi[axis], lo, hi, material, solid);
    }
  }

  // The hall's shell, every face facing in: floor, walls, the ceiling round the skylight (four
  // strips, not one chart with a hole: a hole wastes its area in the atlas) and the skylight's
  // reveal. Not closed (the skylight is open), and the only way light escapes.
  void hall() {
    const Lines& l = hall_lines_;
    const double s = kSkylight;
    rect(l, 1, true, 0, {-kHalfX, 0, -kHalfZ}, {kHalfX, 0, kHalfZ}, kFloor, -1);
    rect(l, 2, true, -kHalfZ, {-kHalfX, 0, 0}, {kHalfX, kHeight, 0}, kPlaster, -1);
    rect(l, 2, false, kHalfZ, {-kHalfX, 0, 0}, {kHalfX, kHeight, 0}, kPlaster, -1);
    rect(l, 0, true, -kHalfX, {0, 0, -kHalfZ}, {0, kHeight, kHalfZ}, kPlaster, -1);
    rect(l, 0, false, kHalfX, {0, 0, -kHalfZ}, {0, kHeight, kHalfZ}, kRedPlaster, -1);
    rect(l, 1, false, kHeight, {-kHalfX, 0, -kHalfZ}, {kHalfX, 0, -s}, kCeiling, -1);
    rect(l, 1, false, kHeight, {-kHalfX, 0, s}, {kHalfX, 0, kHalfZ}, kCeiling, -1);
    rect(l, 1, false, kHeight, {-kHalfX, 0, -s}, {-s, 0, s}, kCeiling, -1);
    rect(l, 1, false, kHeight, {s, 0, -s}, {kHalfX, 0, s}, kCeiling, -1);
    const double top = kHeight + kWell;
    rect(l, 2, true, -s, {-s, kHeight, 0}, {s, top, 0}, kCeiling, -1);
    rect(l, 2, false, s, {-s, kHeight, 0}, {s, top, 0}, kCeiling, -1);
    rect(l, 0, true, -s, {0, kHeight, -s}, {0, top, s}, kCeiling, -1);
    rect(l, 0, false, s, {0, kHeight, -s}, {0, top, s}, kCeiling, -1);
  }

  // The gallery: a rectangular ring of slab from the walls to the hole over the court, its top,
  // underside (four strips each) and inner edge. It has no faces against the walls: those would
  // lie in the walls' planes, facing into them, and a sun from their side would light them
  // through the walls (a receiver in the occluder's plane is not behind it). The walls close it.
  void gallery_slab() {
    const Lines& l = slab_lines_;
    for (const auto& [y, up] : {std::pair{kSlabTop, true}, std::pair{kSlabBottom, false}}) {
      rect(l, 1, up, y, {-kHalfX, 0, -kHalfZ}, {kHalfX, 0, -kHoleZ}, kStone, -1);
      rect(l, 1, up, y, {-kHalfX, 0, kHoleZ}, {kHalfX, 0, kHalfZ}, kStone, -1);
      rect(l, 1, up, y, {-kHalfX, 0, -kHoleZ}, {-kHoleX, 0, kHoleZ}, kStone, -1);
      rect(l, 1, up, y, {kHoleX, 0, -kHoleZ}, {kHalfX, 0, kHoleZ}, kStone, -1);
    }
    rect(l, 2, true, -kHoleZ, {-kHoleX, kSlabBottom, 0}, {kHoleX, kSlabTop, 0}, kStone, -1);
    rect(l, 2, false, kHoleZ, {-kHoleX, kSlabBottom, 0}, {kHoleX, kSlabTop, 0}, kStone, -1);
    rect(l, 0, true, -kHoleX, {0, kSlabBottom, -kHoleZ}, {0, kSlabTop, kHoleZ}, kStone, -1);
    rect(l, 0, false, kHoleX, {0, kSlabBottom, -kHoleZ}, {0, kSlabTop, kHoleZ}, kStone, -1);
  }

  // The column centres (x, z) round the ring, in order, starting at a corner.
  static std::vector<Vec2> ring() {
    std::vector<Vec2> out;
    const int long_bays = static_cast<int>(2 * kRingX / kBay), short_bays = static_cast<int>(2 * kRingZ / kBay);
    for (int i = 0; i < long_bays; ++i) out.push_back({-kRingX + kBay * i, -kRingZ});
    for (int i = 0; i < short_bays; ++i) out.push_back({kRingX, -kRingZ + kBay * i});
    for (int i = 0; i < long_bays; ++i) out.push_back({kRingX - kBay * i, kRingZ});
    for (int i = 0; i < short_bays; ++i) out.push_back({-kRingX, kRingZ - kBay * i});
    return out;
  }
  static bool corner(Vec2 p) { return std::abs(p.x) == kRingX && std::abs(p.y) == kRingZ; }

  // A column: a cylinder from y0 to y1, its side one chart unrolled (u round, v up), each cap
  // one chart. Closed, facing outward.
  void column(double cx, double cz, double y0, double y1) {
    const int solid = solids++;
    const std::size_t before = triangle_count();
    const int n = around_, m = up_;
    const double r = kColumnRadius, chord = 2 * r * std::sin(kPi / n);
    // Round the axis clockwise seen from above (+x towards -z), which with v up faces outward.
    // The vertices sit half a step off the axes, so that no edge of a cap's fan runs along x or
    // z: on the floor's grid such an edge would be an edge of the floor's too (an edge of three
    // triangles, where the engine's chart finder would cut the cap in four). The facets then face
    // along the axes, where the handrails meet them.
    auto rim = [&](int i, double y) {
      const double t = 2 * kPi * ((i % n) + 0.5) / n;
      return Vec3{cx + r * std::cos(t), y, cz - r * std::sin(t)};
    };
    // The side unrolled by the chords, so every triangle keeps its shape exactly.
    add_grid(new_chart(kStone, solid), n, m, [&](int i, int j) { return rim(i, lerp(y0, y1, j, m)); },
             [&](int i, int j) { return Vec2{i * chord, lerp(y0, y1, j, m) - y0}; });
    // The caps, fans round the centre, their UVs their plane's projection, turned to be unmirrored.
    for (const bool top : {true, false}) {
      Chart& c = new_chart(kStone, solid);
      const double y = top ? y1 : y0;
      const Vec3 centre{cx, y, cz};
      auto uv = [&](Vec3 p) { return top ? Vec2{p.z - cz + r, p.x - cx + r} : Vec2{p.x - cx + r, p.z - cz + r}; };
      c.position.push_back(centre);
      c.local.push_back(uv(centre));
      for (int i = 0; i < n; ++i) {
        c.position.push_back(rim(i, y));
        c.local.push_back(uv(rim(i, y)));
      }
      for (int i = 0; i < n; ++i) {
        const auto a = static_cast<std::uint32_t>(1 + i), b = static_cast<std::uint32_t>(1 + (i + 1) % n);
        if (top) c.index.insert(c.index.end(), {0, a, b});  // (centre, rim i, rim i+1) faces up
        else c.index.insert(c.index.end(), {0, b, a});
      }
    }
    column_triangles += triangle_count() - before;
    ++column_count;
  }

  // A semicircular arch: a half-annulus of radii outer - kPier to outer in the vertical plane
  // through `centre` along the x or z axis, extruded kArchDepth across. Closed, facing outward;
  // six charts: both faces and both curved surfaces as strips unrolled along the arc, and the
  // two feet.
  void arch(Vec3 centre, int along, double outer) {
    const int solid = solids++;
    const double inner = outer - kPier, half = kArchDepth / 2;
    const Vec3 ea = along == 0 ? Vec3{1, 0, 0} : Vec3{0, 0, 1}, ey{0, 1, 0}, ed = cross(ea, ey);
    const int n = arc_, nr = across_, nd = across_;
    // Every vertex from this one function of (arc step, radius, depth), so shared edges match.
    auto at = [&](int k, double r, double w) {
      const double phi = kPi * k / n;
      return centre + ea * (r * std::cos(phi)) + ey * (r * std::sin(phi)) + ed * w;
    };
    auto radius = [&](int j) { return lerp(inner, outer, j, nr); };
    auto depth = [&](int j) { return lerp(-half, half, j, nd); };
    auto chord = [&](double r) { return 2 * r * std::sin(kPi / (2 * n)); };
    // The faces, u along the arc by the chord at mid-radius (the inner edge stretched and the
    // outer squeezed by kPier / (2 mid), under 10%), v out from the inner edge. The front (+ed)
    // runs the arc backwards to face its way.
    const double mid = 0.5 * (inner + outer);
    add_grid(new_chart(kStone, solid), n, nr, [&](int i, int j) { return at(n - i, radius(j), half); },
             [&](int i, int j) { return Vec2{i * chord(mid), radius(j) - inner}; });
    add_grid(new_chart(kStone, solid), n, nr, [&](int i, int j) { return at(i, radius(j), -half); },
             [&](int i, int j) { return Vec2{i * chord(mid), radius(j) - inner}; });
    // The intrados (facing down into the opening) and the extrados, unrolled exactly.
    add_grid(new_chart(kStone, solid), n, nd, [&](int i, int j) { return at(n - i, inner, depth(j)); },
             [&](int i, int j) { return Vec2{i * chord(inner), depth(j) + half}; });
    add_grid(new_chart(kStone, solid), n, nd, [&](int i, int j) { return at(i, outer, depth(j)); },
             [&](int i, int j) { return Vec2{i * chord(outer), depth(j) + half}; });
    // The feet, facing down onto the imposts.
    add_grid(new_chart(kStone, solid), nr, nd, [&](int i, int j) { return at(0, radius(i), depth(j)); },
             [&](int i, int j) { return Vec2{radius(i) - inner, depth(j) + half}; });
    add_grid(new_chart(kStone, solid), nr, nd, [&](int i, int j) { return at(n, radius(nr - i), depth(j)); },
             [&](int i, int j) { return Vec2{outer - radius(nr - i), depth(j) + half}; });
  }

  // One storey of the colonnade: the columns, their imposts and the arches between them.
  void colonnade(const Storey& storey) {
    const std::vector<Vec2> columns = ring();
    const double half = kArchDepth / 2;
    for (const Vec2 p : columns) {
      column(p.x, p.y, storey.floor, storey.spring - kImpost);
      // A corner's impost reaches further into the short side: that arch springs beside the long
      // side's arch (see below), not through it.
      Vec3 lo{p.x - kPier, storey.spring - kImpost, p.y - kPier}, hi{p.x + kPier, storey.spring, p.y + kPier};
      if (corner(p)) (p.y < 0 ? hi.z : lo.z) += (p.y < 0 ? 1 : -1) * half;
      box(lo, hi, kStone, whole_lines_);
    }
    for (std::size_t k = 0; k < columns.size(); ++k) {
      const Vec2 a = columns[k], b = columns[(k + 1) % columns.size()];
      const int along = a.y == b.y ? 0 : 2;
      const bool a_first = along == 0 ? a.x < b.x : a.y < b.y;
      const Vec2 lo = a_first ? a : b, hi = a_first ? b : a;
      // At a corner the long side's arch takes the impost's middle; the short side's starts
      // beside it, kArchDepth / 2 on, so the two touch along a line and do not interpenetrate.
      // Those arches are a little narrower and their crowns kArchDepth / 4 below the slab.
      double start = along == 0 ? lo.x : lo.y, end = along == 0 ? hi.x : hi.y;
      if (along == 2 && corner(lo)) start += half;
      if (along == 2 && corner(hi)) end -= half;
      const double c = 0.5 * (start + end);
      arch(along == 0 ? Vec3{c, storey.spring, a.y} : Vec3{a.x, storey.spring, c}, along, 0.5 * (end - start));
    }
  }

  // A box as one chart: its four sides round the axis `axis` unrolled side by side, its two ends
  // folded onto the first side's edges (a cross-shaped net). For the balusters and rails, whose
  // faces as charts of their own would be a few thousand specks in the atlas.
  void box_net(Vec3 lo, Vec3 hi, int axis, int segments, int material) {
    const int solid = solids++;
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;  // cross(e[a1], e[a2]) = e[axis]
    const double len = hi[axis] - lo[axis];
    auto point = [&](double c1, double c2, double c3) {
      Vec3 p;
      p[a1] = c1, p[a2] = c2, p[axis] = c3;
      return p;
    };
    // Round the axis in the order that faces each side outward when v runs along the axis.
    const std::array<Vec2, 5> corners = {Vec2{hi[a1], hi[a2]}, Vec2{lo[a1], hi[a2]}, Vec2{lo[a1], lo[a2]}, Vec2{hi[a1], lo[a2]},
                                         Vec2{hi[a1], hi[a2]}};
    Chart& c = new_chart(material, solid);
    double u0 = 0;
    for (int side = 0; side < 4; ++side) {
      const Vec2 p = corners[static_cast<std::size_t>(side)], q = corners[static_cast<std::size_t>(side + 1)];
      const double width = std::abs(q.x - p.x) + std::abs(q.y - p.y);
      add_grid(
          c, 1, segments, [&](int i, int j) { const Vec2 e = i == 0 ? p : q; return point(e.x, e.y, lerp(lo[axis], hi[axis], j, segments)); },
          [&](int i, int j) { return Vec2{u0 + i * width, lerp(lo[axis], hi[axis], j, segments) - lo[axis]}; });
      u0 += width;
    }
    // The ends, each folded about its edge with the first side so their UVs meet it there.
    for (const bool top : {true, false}) {
      const auto base = static_cast<std::uint32_t>(c.position.size());
      for (int k = 0; k < 4; ++k) {
        const Vec2 e = corners[static_cast<std::size_t>(k)];
        c.position.push_back(point(e.x, e.y, top ? hi[axis] : lo[axis]));
        const double fold = hi[a2] - e.y;
        c.local.push_back({hi[a1] - e.x, top ? len + fold : -fold});
      }
      if (top) c.index.insert(c.index.end(), {base, base + 1, base + 2, base, base + 2, base + 3});
      else c.index.insert(c.index.end(), {base, base + 3, base + 2, base, base + 2, base + 1});
    }
  }

  // Along each bay of the gallery between the upper columns: a handrail from column to column
  // (its ends flat against a facet of each: around_ is a multiple of 4, so facets face along x
  // and z) on evenly spaced balusters standing on the slab.
  void balustrade() {
    const std::vector<Vec2> columns = ring();
    const double r = kColumnRadius * std::cos(kPi / around_), rail_bottom = kRailTop - kRailHeight;  // r: to a facet
    for (std::size_t k = 0; k < columns.size(); ++k) {
      const Vec2 a = columns[k], b = columns[(k + 1) % columns.size()];
      const int along = a.y == b.y ? 0 : 2, across = 2 - along;
      const double line = along == 0 ? a.y : a.x;  // the colonnade's line, across
      const double from = std::min(along == 0 ? a.x : a.y, along == 0 ? b.x : b.y) + r;
      const double to = std::max(along == 0 ? a.x : a.y, along == 0 ? b.x : b.y) - r;
      auto span = [&](double a0, double a1, double c0, double c1, double y0, double y1) {
        Vec3 lo, hi;
        lo[along] = a0, hi[along] = a1, lo[across] = c0, hi[across] = c1, lo.y = y0, hi.y = y1;
        return std::pair{lo, hi};
      };
      const auto [rail_lo, rail_hi] = span(from, to, line - kRailHalfWidth, line + kRailHalfWidth, rail_bottom, kRailTop);
      box_net(rail_lo, rail_hi, along, std::max(1, static_cast<int>(std::lround((to - from) / step_))), kIron);
      const int count = static_cast<int>(std::floor((to - from) / kBalusterPitch + 1e-9));
      const double first = from + 0.5 * ((to - from) - (count - 1) * kBalusterPitch);
      for (int i = 0; i < count; ++i) {
        const double x = first + i * kBalusterPitch;
        const auto [lo, hi] = span(x - kBalusterHalf, x + kBalusterHalf, line - kBalusterHalf, line + kBalusterHalf, kSlabTop, rail_bottom);
        box_net(lo, hi, 1, 1, kIron);
      }
    }
  }

  std::size_t triangle_count() const {
    std::size_t n = 0;
    for (const Chart& c : charts) n += c.index.size() / 3;
    return n;
  }
};

// ---- The atlas: every chart at one density (texels per metre) in its own rectangle. ----

struct Placement {
  int x = 0, y = 0, w = 0, h = 0;  // texels
};

// Texels a chart side of `metres` takes: rounded up, plus one, so half a texel of margin lies
// between the chart and its rectangle's border on either side.
int side_texels(double metres, double density) { return static_cast<int>(std::ceil(metres * density - 1e-6)) + 1; }

// Skyline packing, tallest first: the atlas keeps, per texel column, the first row free above
// what is placed, and each rectangle goes where it lands lowest (leftmost of equals). A shelf
// packer loses the space over every chart lower than its shelf's tallest; this one only the
// pockets under overhangs. Each rectangle claims kPadding more texels to its right and above it,
// and the atlas's first kPadding rows and columns stay empty: kPadding texels between any two
// rectangles and round the border. False when the charts do not fit.
bool pack(const std::vector<Vec2>& size, double density, int resolution, std::vector<Placement>& out) {
  std::vector<Placement> rect(size.size());
  for (std::size_t i = 0; i < size.size(); ++i) rect[i].w = side_texels(size[i].x, density), rect[i].h = side_texels(size[i].y, density);
  std::vector<std::size_t> order(size.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return rect[a].h > rect[b].h; });
  std::vector<int> sky(static_cast<std::size_t>(resolution), kPadding);
  std::vector<int> window;  // a deque of columns, by index, for the sliding maximum of sky
  for (std::size_t i : order) {
    Placement& r = rect[i];
    const int span = r.w + kPadding;
    if (kPadding + span > resolution) return false;
    // The lowest row the rectangle can sit at, for each left column x: max(sky[x, x + span)).
    int best_x = -1, best_y = resolution;
    window.clear();
    std::size_t head = 0;
    for (int x = kPadding; x < resolution; ++x) {
      while (window.size() > head && sky[static_cast<std::size_t>(window.back())] <= sky[static_cast<std::size_t>(x)]) window.pop_back();
      window.push_back(x);
      const int left = x - span + 1;
      if (left < kPadding) continue;
      if (window[head] < left) ++head;
      const int y = sky[static_cast<std::size_t>(window[head])];
      if (y < best_y) best_x = left, best_y = y;
    }
    if (best_x < 0 || best_y + r.h + kPadding > resolution) return false;
    r.x = best_x, r.y = best_y;
    for (int x = best_x; x < best_x + span; ++x) sky[static_cast<std::size_t>(x)] = best_y + r.h + kPadding;
  }
  out = std::move(rect);
  return true;
}

struct Layout {
  double density = 0;  // texels per metre
  std::vector<Placement> rect;
  double used_fraction = 0;  // the rectangles' texels / the atlas's
};

// Lays every chart out at the highest common density that fits (bisection): uniform texel size
// over the whole scene, as a lightmap wants. Fills each chart's `lightmap` UVs.
Layout lay_out(std::vector<Chart>& charts, int resolution) {
  std::vector<Vec2> size(charts.size());
  double bound_area = 0;
  for (std::size_t c = 0; c < charts.size(); ++c) {
    Chart& chart = charts[c];
    Vec2 lo{1e300, 1e300}, hi{-1e300, -1e300};
    for (const Vec2 p : chart.local) lo = {std::min(lo.x, p.x), std::min(lo.y, p.y)}, hi = {std::max(hi.x, p.x), std::max(hi.y, p.y)};
    // A quarter turn (unmirrored) makes every chart wider than tall: packed tallest first, wide
    // rectangles leave fewer and smaller pockets.
    if (hi.y - lo.y > hi.x - lo.x) {
      for (Vec2& p : chart.local) p = {-p.y, p.x};
      const Vec2 turned_lo{-hi.y, lo.x}, turned_hi{-lo.y, hi.x};
      lo = turned_lo, hi = turned_hi;
    }
    for (Vec2& p : chart.local) p = p - lo;
    size[c] = hi - lo;
    bound_area += size[c].x * size[c].y;
  }
  Layout layout;
  if (!pack(size, 1e-9, resolution, layout.rect))
    throw std::runtime_error(std::to_string(charts.size()) + " charts do not fit a " + std::to_string(resolution) + "^2 atlas even at one texel each");
  double lo = 0, hi = resolution / std::sqrt(bound_area);  // no denser than the rectangles' area alone allows
  for (int i = 0; i < 50; ++i) {
    const double mid = 0.5 * (lo + hi);
    (pack(size, mid, resolution, layout.rect) ? lo : hi) = mid;
  }
  layout.density = lo;
  pack(size, lo, resolution, layout.rect);
  double used = 0;
  for (std::size_t c = 0; c < charts.size(); ++c) {
    const Placement& r = layout.rect[c];
    used += static_cast<double>(r.w) * r.h;
    charts[c].lightmap.clear();
    for (const Vec2 p : charts[c].local)
      charts[c].lightmap.push_back(Vec2{r.x + 0.5 + p.x * lo, r.y + 0.5 + p.y * lo} * (1.0 / resolution));
  }
  layout.used_fraction = used / (static_cast<double>(resolution) * resolution);
  return layout;
}

// ---- Checks ----

// Sutherland-Hodgman against one side of a texel: keep where coordinate `axis` is >= bound
// (keep_above) or <= bound.
double polygon_area(const std::vector<Vec2>& poly) {
  double twice = 0;
  for (std::size_t i = 0; i < poly.size(); ++i) twice += cross(poly[i], poly[(i + 1) % poly.size()]);
  return 0.5 * std::abs(twice);
}

// What the file will hold: single-precision positions and UVs.
Vec3 as_stored(Vec3 p) { return {static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.z)}; }
Vec2 as_stored(Vec2 p) { return {static_cast<float>(p.x), static_cast<float>(p.y)}; }

struct Report {
  std::size_t triangles = 0, covered_texels = 0, shared_texels = 0, outside_rect = 0, mirrored = 0, degenerate = 0;
  int open_solids = 0, inward_solids = 0;
  bool ok() const { return shared_texels + outside_rect + mirrored + degenerate == 0 && open_solids + inward_solids == 0; }
};

// Every solid closed (each edge used once each way, by position as stored) and facing outward
// (positive signed volume).
void check_solids(const std::vector<Chart>& charts, int solids, Report& report) {
  struct Key {
    std::uint32_t x, y, z;
    bool operator==(const Key&) const = default;
  };
  struct KeyHash {
    std::size_t operator()(const Key& k) const { return (std::size_t{k.x} * 73856093u) ^ (std::size_t{k.y} * 19349663u) ^ (std::size_t{k.z} * 83492791u); }
  };
  std::vector<std::vector<const Chart*>> parts(static_cast<std::size_t>(solids));
  for (const Chart& c : charts)
    if (c.solid >= 0) parts[static_cast<std::size_t>(c.solid)].push_back(&c);
  for (const auto& part : parts) {
    std::unordered_map<Key, std::uint32_t, KeyHash> weld;
    std::unordered_map<std::uint64_t, int> edges;  // directed (from << 32 | to) -> uses
    double volume = 0;
    for (const Chart* c : part)
      for (std::size_t t = 0; t + 2 < c->index.size(); t += 3) {
        std::array<std::uint32_t, 3> id;
        std::array<Vec3, 3> p;
        for (std::size_t k = 0; k < 3; ++k) {
          p[k] = as_stored(c->position[c->index[t + k]]);
          const Key key{std::bit_cast<std::uint32_t>(static_cast<float>(p[k].x)), std::bit_cast<std::uint32_t>(static_cast<float>(p[k].y)),
                        std::bit_cast<std::uint32_t>(static_cast<float>(p[k].z))};
          id[k] = weld.emplace(key, static_cast<std::uint32_t>(weld.size())).first->second;
        }
        volume += dot(p[0], cross(p[1], p[2])) / 6;
        for (std::size_t k = 0; k < 3; ++k) ++edges[(std::uint64_t{id[k]} << 32) | id[(k + 1) % 3]];
      }
    bool closed = true;
    for (const auto& [edge, uses] : edges) {
      const auto reverse = edges.find((edge << 32) | (edge >> 32));
      closed = closed && uses == 1 && reverse != edges.end() && reverse->second == 1;
    }
    report.open_solids += closed ? 0 : 1;
    report.inward_solids += volume > 0 ? 0 : 1;
  }
}

// The atlas as the bake will see it: each triangle clipped to the texels under it. A texel with
// a piece of two charts means they overlap (or lie closer than a texel); the texels covered are
// what the bake's elements will be.
void check_atlas(const std::vector<Chart>& charts, const Layout& layout, int resolution, Report& report) {
  std::vector<int> owner(static_cast<std::size_t>(resolution) * static_cast<std::size_t>(resolution), -1);
  std::vector<Vec2> poly, scratch;
  for (std::size_t c = 0; c < charts.size(); ++c) {
    const Chart& chart = charts[c];
    const Placement& r = layout.rect[c];
    for (const Vec2 uv : chart.lightmap) {
      const Vec2 q = as_stored(uv) * static_cast<double>(resolution);
      const double tol = 1e-3;
      if (q.x < r.x - tol || q.y < r.y - tol || q.x > r.x + r.w + tol || q.y > r.y + r.h + tol) ++report.outside_rect;
    }
    for (std::size_t t = 0; t + 2 < chart.index.size(); t += 3) {
      ++report.triangles;
      std::array<Vec2, 3> p;
      std::array<Vec3, 3> w;
      for (std::size_t k = 0; k < 3; ++k) {
        p[k] = as_stored(chart.lightmap[chart.index[t + k]]) * static_cast<double>(resolution);
        w[k] = as_stored(chart.position[chart.index[t + k]]);
      }
      if (!(length(cross(w[1] - w[0], w[2] - w[0])) > 1e-12)) ++report.degenerate;
      if (!(cross(p[1] - p[0], p[2] - p[0]) > 0)) ++report.mirrored;  // also UV-degenerate
      const int x0 = std::max(0, static_cast<int>(std::floor(std::min({p[0].x, p[1].x, p[2].x}))));
      const int y0 = std::max(0, static_cast<int>(std::floor(std::min({p[0].y, p[1].y, p[2].y}))));
      const int x1 = std::min(resolution - 1, static_cast<int>(std::floor(std::max({p[0].x, p[1].x, p[2].x}))));
      const int y1 = std::min(resolution - 1, static_cast<int>(std::floor(std::max({p[0].y, p[1].y, p[2].y}))));
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          poly.assign(p.begin(), p.end());
          clip_to_texel(poly, x, y, scratch);  // as build_elements clips
          if (poly.size() < 3 || !(polygon_area(poly) > 1e-12)) continue;
          int& o = owner[static_cast<std::size_t>(y) * static_cast<std::size_t>(resolution) + static_cast<std::size_t>(x)];
          if (o < 0) o = static_cast<int>(c), ++report.covered_texels;
          else if (o != static_cast<int>(c)) ++report.shared_texels;
        }
    }
  }
}

}  // namespace
}  // namespace radbake::bench

int main(int argc, char** argv) {
  using namespace radbake;
  using namespace radbake::bench;
  CLI::App app("Write the atrium, a large architectural test scene with its own lightmap UVs, as GLB");
  std::string out = "atrium.glb";
  double detail = 1, sun = 4, lamp = 250;
  int resolution = 512;
  app.add_option("--out", out, "GLB file to write")->capture_default_str();
  app.add_option("--detail", detail, "Tessellation scale: segments x detail, triangles ~ detail^2")
      ->check(CLI::Range(0.1, 8.0))->capture_default_str();
  app.add_option("--atlas", resolution, "Lightmap resolution the UVs are laid out for (bake with lightmap.resolution the same)")
      ->check(CLI::Range(64, 16384))->capture_default_str();
  app.add_option("--sun", sun, "Sun irradiance, W/m^2 on a surface facing it")->check(CLI::Range(0.0, 1e6))->capture_default_str();
  app.add_option("--lamp", lamp, "Each lamp's radiant intensity, W/sr")->check(CLI::Range(0.0, 1e9))->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  try {
    Atrium atrium(detail);
    const Layout layout = lay_out(atrium.charts, resolution);
    Report report;
    check_solids(atrium.charts, atrium.solids, report);
    check_atlas(atrium.charts, layout, resolution, report);

    test::SceneBuilder builder;
    for (const test::MaterialSpec& m : kMaterials) builder.add_material(m);
    // One mesh per material, its charts' vertices side by side.
    for (int m = 0; m < static_cast<int>(std::size(kMaterials)); ++m) {
      std::vector<Vec3> positions;
      std::vector<Vec2> uv1;
      std::vector<std::uint32_t> indices;
      for (const Chart& c : atrium.charts) {
        if (c.material != m) continue;
        const auto base = static_cast<std::uint32_t>(positions.size());
        positions.insert(positions.end(), c.position.begin(), c.position.end());
        uv1.insert(uv1.end(), c.lightmap.begin(), c.lightmap.end());
        for (std::uint32_t i : c.index) indices.push_back(base + i);
      }
      if (!indices.empty()) builder.add_mesh(positions, indices, m, uv1);
    }
    // The sun 30 degrees from the zenith, from the -x side and a little -z: its patch of the
    // floor lies in the court on the +x side of the skylight, over two of the boxes.
    const double tilt = 30 * kPi / 180, azimuth = 15 * kPi / 180;
    builder.add_light({.type = "directional", .intensity = sun,
                       .direction = {std::sin(tilt) * std::cos(azimuth), -std::cos(tilt), std::sin(tilt) * std::sin(azimuth)}});
    // Lamps in the ambulatory under the gallery, below the slab and above the arches' springing.
    // Their intensity is a radiant intensity, W/sr (docs/units.md): at 250 W/sr the floor under
    // one gets 12 W/m^2, over three times the sun's patch, and the three emit 40 times the power the
    // sun brings in; --lamp 20 makes the sun's patch the brightest thing in the hall.
    for (const Vec3 at : {Vec3{-7, 4.5, -8}, Vec3{7, 4.5, -8}, Vec3{0, 4.5, 8}})
      builder.add_light({.type = "point", .intensity = lamp, .position = at});
    const std::vector<std::uint8_t> glb = builder.glb();

    // The engine's own view of the file: the loader's warnings and the charts it finds in
    // TEXCOORD_1 (triangles joined by an edge with the same UVs on both sides).
    const Scene scene = load_scene(glb);
    const Atlas atlas = build_atlas(scene, parse_settings({"lightmap.resolution=" + std::to_string(resolution)}));

    std::printf("atrium: %zu triangles (%zu in the %d columns), %zu charts, %d closed solids\n", report.triangles,
                atrium.column_triangles, atrium.column_count, atrium.charts.size(), atrium.solids);
    std::printf("atlas %d^2: %.2f texels per metre (%.3f m texels), chart rectangles %.1f%% of it, %zu texels covered (%.1f%%)\n",
                resolution, layout.density, 1 / layout.density, 100 * layout.used_fraction, report.covered_texels,
                100.0 * static_cast<double>(report.covered_texels) / (static_cast<double>(resolution) * resolution));
    std::printf("checks: %d open and %d inward-facing solids, %zu texels shared by two charts, %zu UVs outside their chart's "
                "rectangle, %zu mirrored or UV-degenerate and %zu zero-area triangles\n",
                report.open_solids, report.inward_solids, report.shared_texels, report.outside_rect, report.mirrored, report.degenerate);
    std::printf("loader: %zu triangles, %zu lights, %zu warnings; its atlas from TEXCOORD_1: %d charts\n", scene.triangles.size(),
                scene.lights.size(), scene.report.warnings.size(), atlas.chart_count);
    for (const std::string& w : scene.report.warnings) std::printf("  warning: %s\n", w.c_str());
    // More charts there than here is no error in the file: the engine joins triangles only
    // across edges of exactly two, so an edge of this scene's charts that another surface's edge
    // lies on (a solid standing on a grid line) cuts that chart in its view.
    if (atlas.chart_count != static_cast<int>(atrium.charts.size()))
      std::printf("note: the engine's chart finder sees %d charts, not %zu: some chart edge is also another surface's\n",
                  atlas.chart_count, atrium.charts.size());
    const bool ok = report.ok() && scene.report.warnings.empty() && !atlas.generated && scene.triangles.size() == report.triangles;
    if (!ok) {
      std::fprintf(stderr, "error: the atrium fails its checks; nothing written\n");
      return 1;
    }
    std::ofstream file(out, std::ios::binary);
    file.write(reinterpret_cast<const char*>(glb.data()), static_cast<std::streamsize>(glb.size()));
    if (!file) throw std::runtime_error(out + ": cannot write");
    std::printf("wrote %s (%.1f MB)\n", out.c_str(), static_cast<double>(glb.size()) / 1e6);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
