#include "elements.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace radbake {
namespace {

// Sutherland-Hodgman against one axis-aligned half-plane.
void clip(std::vector<Vec2>& poly, int axis, double bound, bool keep_greater, std::vector<Vec2>& scratch) {
  scratch.clear();
  auto inside = [&](Vec2 p) { double v = axis == 0 ? p.x : p.y; return keep_greater ? v >= bound : v <= bound; };
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const Vec2 a = poly[i], b = poly[(i + 1) % poly.size()];
    const bool ia = inside(a), ib = inside(b);
    if (ia) scratch.push_back(a);
    if (ia != ib) {
      const double va = axis == 0 ? a.x : a.y, vb = axis == 0 ? b.x : b.y;
      const double t = (bound - va) / (vb - va);
      scratch.push_back(a + (b - a) * t);
    }
  }
  poly.swap(scratch);
}

// Area and centroid of a simple polygon (shoelace).
std::pair<double, Vec2> area_centroid(const std::vector<Vec2>& poly) {
  double twice_area = 0;
  Vec2 c{};
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const Vec2 a = poly[i], b = poly[(i + 1) % poly.size()];
    const double w = cross(a, b);
    twice_area += w;
    c = c + (a + b) * w;
  }
  if (std::abs(twice_area) < 1e-300) return {0, {}};
  return {std::abs(twice_area) * 0.5, c * (1.0 / (3.0 * twice_area))};
}

struct Piece {
  std::uint32_t texel;
  std::uint32_t triangle;
  double area;       // world m^2
  Vec3 position;     // world centroid of the piece
  Vec3 reflectance;
  Vec3 emission;     // radiance
};

Vec3 material_value(const Scene& scene, const TextureRef& ref, Vec3 factor, const Triangle& t, Vec3 bary) {
  if (ref.texture < 0) return factor;
  const auto& uv = ref.texcoord == 0 ? t.uv0 : t.uv1;
  if ((ref.texcoord == 0 && !t.has_uv0) || (ref.texcoord == 1 && !t.has_uv1)) return factor;
  const Vec2 at = uv[0] * bary.x + uv[1] * bary.y + uv[2] * bary.z;
  return factor * scene.textures[ref.texture].sample(ref.transformed(at));
}

}  // namespace

void clip_to_texel(std::vector<Vec2>& poly, int x, int y, std::vector<Vec2>& scratch) {
  clip(poly, 0, x, true, scratch);
  if (poly.size() >= 3) clip(poly, 0, x + 1, false, scratch);
  if (poly.size() >= 3) clip(poly, 1, y, true, scratch);
  if (poly.size() >= 3) clip(poly, 1, y + 1, false, scratch);
}

bool texel_inside(const std::array<Vec2, 3>& p, int x, int y) {
  const double winding = cross(p[1] - p[0], p[2] - p[0]) > 0 ? 1.0 : -1.0;
  for (int k = 0; k < 3; ++k) {
    const Vec2 a = p[k], edge = p[(k + 1) % 3] - a;
    for (const Vec2 corner : {Vec2{double(x), double(y)}, Vec2{x + 1.0, double(y)}, Vec2{double(x), y + 1.0}, Vec2{x + 1.0, y + 1.0}})
      if (!(winding * cross(edge, corner - a) > 0)) return false;
  }
  return true;
}

bool lookup_reads_texel(const std::array<Vec2, 3>& p, int x, int y) {
  // Separating axes of the closed triangle and the open square of side 2 around the centre:
  // the two coordinate axes and the edges' normals (a zero edge has none). The square is a
  // millionth of a texel smaller, so a chart whose corner lies exactly on its edge does not read
  // the texel after UVs' rounding (weights that small change nothing).
  const Vec2 centre{x + 0.5, y + 0.5};
  const auto apart = [&](Vec2 axis) {
    const double c = dot(centre, axis), reach = (1 - 1e-6) * (std::abs(axis.x) + std::abs(axis.y));
    const double a = dot(p[0], axis), b = dot(p[1], axis), d = dot(p[2], axis);
    return std::max({a, b, d}) <= c - reach || std::min({a, b, d}) >= c + reach;
  };
  if (apart({1, 0}) || apart({0, 1})) return false;
  for (int k = 0; k < 3; ++k) {
    const Vec2 edge = p[(k + 1) % 3] - p[k];
    if ((edge.x != 0 || edge.y != 0) && apart({-edge.y, edge.x})) return false;
  }
  return true;
}

TexelSpan lookup_reach(double low, double high, int lowest, int highest) {
  // Clamped as doubles, so that a far-off coordinate cannot overflow the cast.
  return {static_cast<int>(std::max<double>(lowest, std::floor(low - 1.5) + 1)),
          static_cast<int>(std::min<double>(highest, std::ceil(high + 0.5) - 1))};
}

std::vector<std::int32_t> lookup_owners(const Atlas& atlas) {
  const int res = atlas.resolution;
  std::vector<std::int32_t> owner(static_cast<std::size_t>(res) * res, kNoChart);
  for (std::size_t t = 0; t < atlas.uv.size(); ++t) {
    std::array<Vec2, 3> p;
    for (int k = 0; k < 3; ++k) p[k] = atlas.uv[t][k] * static_cast<double>(res);
    const auto [min_x, max_x] = std::minmax({p[0].x, p[1].x, p[2].x});
    const auto [min_y, max_y] = std::minmax({p[0].y, p[1].y, p[2].y});
    // Centres x + 0.5 within (min - 1, max + 1); NaN UVs (refused at load) would read nothing.
    if (!(max_x > -1.5 && min_x < res + 1.5 && max_y > -1.5 && min_y < res + 1.5)) continue;
    const TexelSpan xs = lookup_reach(min_x, max_x, 0, res - 1), ys = lookup_reach(min_y, max_y, 0, res - 1);
    const auto chart = static_cast<std::int32_t>(atlas.chart[t]);
    for (int y = ys.first; y <= ys.last; ++y)
      for (int x = xs.first; x <= xs.last; ++x) {
        std::int32_t& o = owner[static_cast<std::size_t>(y) * res + x];
        if (o == chart || o == kManyCharts || !lookup_reads_texel(p, x, y)) continue;
        o = o == kNoChart ? chart : kManyCharts;
      }
  }
  return owner;
}

Elements build_elements(const Scene& scene, const Atlas& atlas, Faces two_sided_faces, const SetupStop& stop) {
  const int res = atlas.resolution;
  std::vector<Piece> pieces;
  Elements out;
  out.atlas_resolution = res;
  out.front_charts = static_cast<std::uint32_t>(atlas.chart_count);
  std::vector<Vec2> poly, scratch;

  for (std::size_t ti = 0; ti < scene.triangles.size(); ++ti) {
    const Triangle& tri = scene.triangles[ti];
    const Material& mat = scene.materials[tri.material];
    std::array<Vec2, 3> p;
    for (int k = 0; k < 3; ++k) p[k] = atlas.uv[ti][k] * static_cast<double>(res);
    const double uv_area = 0.5 * std::abs(cross(p[1] - p[0], p[2] - p[0]));
    const double world_area = tri.area();
    auto add_piece = [&](int x, int y, Vec2 centroid, double world) {
      // Barycentrics of the centroid in the UV triangle give the world position and the
      // texture coordinates the material is sampled at.
      const double d = cross(p[1] - p[0], p[2] - p[0]);
      Vec3 bary{1.0 / 3, 1.0 / 3, 1.0 / 3};
      if (std::abs(d) > 0) {
        const double b1 = cross(centroid - p[0], p[2] - p[0]) / d;
        const double b2 = cross(p[1] - p[0], centroid - p[0]) / d;
        bary = {1 - b1 - b2, b1, b2};
      }
      Piece piece;
      piece.texel = static_cast<std::uint32_t>(y) * static_cast<std::uint32_t>(res) + static_cast<std::uint32_t>(x);
      piece.triangle = static_cast<std::uint32_t>(ti);
      piece.area = world;
      piece.position = tri.position[0] * bary.x + tri.position[1] * bary.y + tri.position[2] * bary.z;
      piece.reflectance = material_value(scene, mat.base_color_texture, mat.base_color, tri, bary);
      piece.emission = material_value(scene, mat.emissive_texture, mat.emission, tri, bary);
      pieces.push_back(piece);
    };

    if (!(uv_area > 1e-12)) {
      // No extent in the atlas: the whole triangle goes to the texel under its UV centroid.
      ++out.uv_degenerate_triangles;
      const Vec2 c = (p[0] + p[1] + p[2]) * (1.0 / 3);
      const int x = static_cast<int>(std::floor(c.x)), y = static_cast<int>(std::floor(c.y));
      if (x < 0 || y < 0 || x >= res || y >= res) {
        ++out.clipped_triangles;
        out.clipped_area += world_area;
        continue;
      }
      add_piece(x, y, c, world_area);
      continue;
    }
    const double world_per_uv = world_area / uv_area;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({p[0].x, p[1].x, p[2].x}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({p[0].y, p[1].y, p[2].y}))));
    const int x1 = std::min(res - 1, static_cast<int>(std::floor(std::max({p[0].x, p[1].x, p[2].x}))));
    const int y1 = std::min(res - 1, static_cast<int>(std::floor(std::max({p[0].y, p[1].y, p[2].y}))));
    double kept_uv = 0;
    for (int y = y0; y <= y1; ++y) {
      stop.check();
      for (int x = x0; x <= x1; ++x) {
        poly.assign(p.begin(), p.end());
        clip_to_texel(poly, x, y, scratch);
        if (poly.size() < 3) continue;
        const auto [a, c] = area_centroid(poly);
        if (!(a > 0)) continue;
        kept_uv += a;
        add_piece(x, y, c, a * world_per_uv);
      }
    }
    // Lost to the atlas's edge, not to rounding: clipping a triangle of a small fraction of a
    // texel (a CAD fillet's facet) loses ~1e-14 texel^2, far more than 1e-9 of its own area.
    if (uv_area - kept_uv > 1e-9 * uv_area + 1e-9) {
      ++out.clipped_triangles;
      out.clipped_area += (uv_area - kept_uv) * world_per_uv;
    }
  }

  // The pieces by texel, each texel's in the order they were made: a counting sort, stable as
  // the std::stable_sort it replaced (so the elements are the same to the bit), linear, and 4
  // bytes of index a piece where the sort moved 88-byte pieces through a buffer as large as all
  // of them. start[t] .. start[t + 1] end up holding texel t's pieces.
  std::vector<std::uint32_t> start(static_cast<std::size_t>(res) * res + 1, 0);
  for (const Piece& pc : pieces) ++start[pc.texel + 1];
  std::partial_sum(start.begin(), start.end(), start.begin());
  std::vector<std::uint32_t> by_texel(pieces.size());
  for (std::size_t k = pieces.size(); k-- > 0;) by_texel[--start[pieces[k].texel + 1]] = static_cast<std::uint32_t>(k);
  stop.check();
  for (std::size_t i = 0, merged = 0; i < by_texel.size(); ++merged) {
    if (merged % 65536 == 0) stop.check();
    std::size_t j = i;
    double area = 0, largest = -1;
    Vec3 position{}, normal{}, reflectance{}, emission{}, dominant_position{};
    const Piece& first = pieces[by_texel[i]];
    std::uint32_t dominant = first.triangle;
    bool one_plane = true;
    for (; j < by_texel.size() && pieces[by_texel[j]].texel == first.texel; ++j) {
      const Piece& pc = pieces[by_texel[j]];
      area += pc.area;
      position += pc.position * pc.area;
      normal += scene.triangles[pc.triangle].normal() * pc.area;
      reflectance += pc.reflectance * pc.area;
      emission += pc.emission * pc.area;
      if (pc.area > largest) largest = pc.area, dominant = pc.triangle, dominant_position = pc.position;
      one_plane = one_plane && dot(scene.triangles[pc.triangle].normal(), scene.triangles[first.triangle].normal()) > 1 - 1e-9;
    }
    const std::uint32_t texel = first.texel;
    i = j;
    if (!(area > 0)) continue;
    // Pieces on one plane: their centroid lies on it. Pieces on a fold (a curved chart's texel
    // across an edge between facets) have their centroid off the surface, inside a convex body
    // by up to a texel x the fold's angle, where every ray from it is blocked and the texel bakes
    // black: there the element sits on its largest piece's centroid, which is on the surface.
    position = one_plane ? position / area : dominant_position;
    normal = length(normal) > 0 ? normalize(normal) : scene.triangles[dominant].normal();
    reflectance = reflectance / area;
    const bool two_sided = scene.triangles[dominant].double_sided;
    const bool separate = two_sided && two_sided_faces == Faces::separate;
    // Exitance: pi x radiance per emitting face; one element for two faces emits from both.
    emission = emission / area * (kPi * (two_sided && !separate ? 2.0 : 1.0));
    const auto push = [&](Vec3 n, std::uint32_t chart, bool back) {
      out.texel.push_back(texel);
      out.position_x.push_back(position.x);
      out.position_y.push_back(position.y);
      out.position_z.push_back(position.z);
      out.normal_x.push_back(static_cast<float>(n.x));
      out.normal_y.push_back(static_cast<float>(n.y));
      out.normal_z.push_back(static_cast<float>(n.z));
      out.area.push_back(static_cast<float>(area));
      out.reflectance_r.push_back(static_cast<float>(reflectance.x));
      out.reflectance_g.push_back(static_cast<float>(reflectance.y));
      out.reflectance_b.push_back(static_cast<float>(reflectance.z));
      out.emission_r.push_back(static_cast<float>(emission.x));
      out.emission_g.push_back(static_cast<float>(emission.y));
      out.emission_b.push_back(static_cast<float>(emission.z));
      out.triangle.push_back(dominant);
      out.chart.push_back(chart);
      out.two_sided.push_back(two_sided && !separate ? 1u : 0u);
      out.back.push_back(back ? 1u : 0u);
    };
    const auto chart = static_cast<std::uint32_t>(atlas.chart[dominant]);
    push(normal, chart, false);
    if (separate) push(normal * -1.0, out.front_charts + chart, true);
  }
  return out;
}

std::size_t Elements::back_count() const { return static_cast<std::size_t>(std::count(back.begin(), back.end(), 1u)); }

std::vector<std::uint8_t> stored_faces(const Elements& elements, const std::vector<double>& irradiance, const std::string& mode) {
  const std::size_t n = elements.size();
  std::vector<std::uint8_t> stored(n, 1);
  // Per front chart: the power its front and its back faces received, and their area (one face's).
  const std::uint32_t charts = elements.front_charts;
  std::vector<double> front_power(charts, 0), back_power(charts, 0), area(charts, 0);
  for (std::size_t i = 0; i < n; ++i) {
    if (!elements.back[i] && (i + 1 == n || !elements.back[i + 1])) continue;  // one face only
    const double power = (irradiance[3 * i] + irradiance[3 * i + 1] + irradiance[3 * i + 2]) * elements.area[i];
    const std::uint32_t chart = elements.back[i] ? elements.chart[i] - charts : elements.chart[i];
    (elements.back[i] ? back_power : front_power)[chart] += power;
    if (elements.back[i]) area[chart] += elements.area[i];
  }
  // A face lit at under 5% of the brightest face's mean counts as unlit: a back inside a thin
  // solid gathers a little light at the solid's edges where the visibility map cannot resolve
  // the few millimetres (tests/unit/two_sided_test.cpp), and must not win over a dark front.
  double brightest = 0;
  for (std::uint32_t c = 0; c < charts; ++c)
    if (area[c] > 0) brightest = std::max({brightest, front_power[c] / area[c], back_power[c] / area[c]});
  for (std::size_t i = 0; i < n; ++i) {
    if (!elements.back[i]) continue;  // a back face follows its front
    const std::uint32_t c = elements.chart[i] - charts;
    const bool back = mode == "back" || (mode == "auto" && back_power[c] > front_power[c] && back_power[c] >= 0.05 * brightest * area[c]);
    stored[i] = back ? 1 : 0;
    stored[i - 1] = back ? 0 : 1;
  }
  return stored;
}

}  // namespace radbake
