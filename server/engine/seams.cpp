#include "seams.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <unordered_map>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

namespace radbake {
namespace {

// Shading normals this close count as one (exporters write a smooth vertex's normal once, or
// average it again per face with rounding); face normals this close count as coplanar.
const double kSameShadingNormal = std::cos(2.0 * kPi / 180.0);
const double kCoplanar = std::cos(1.0 * kPi / 180.0);
// Weights of the least squares (seams.h): a covered texel's own value, a dilated texel's, and
// the agreement of one sample's two lookups. With lambda = 100 a seam between two covered
// texels keeps 1 / (1 + 2 lambda) = 0.5% of its step; the dilated texels, weighted 100 times
// less, move first.
constexpr double kCoveredWeight = 1;
constexpr double kDilatedWeight = 0.1;
constexpr double kSeamWeight = 1000;
// Rounds of pinning texels the solve took outside their bounds, and the weight that pins them.
constexpr int kBoundRounds = 8;
constexpr double kPinnedWeight = 1e4;
// Samples along a seam per texel of its longer side.
constexpr double kSamplesPerTexel = 3;

using PointKey = std::array<std::int64_t, 3>;

struct EdgeUse {
  std::array<std::int64_t, 6> key;  // the two endpoints' keys, smaller first
  std::uint32_t triangle;
  int corner;  // the edge runs from corner to corner + 1
};

// GL's bilinear footprint of `uv` with clamped edges: texel centres at (i + 0.5) / res.
struct Footprint {
  std::array<std::uint32_t, 4> texel;
  std::array<double, 4> weight;
};

Footprint footprint(Vec2 uv, int res) {
  const double fx = uv.x * res - 0.5, fy = uv.y * res - 0.5;
  const double x0 = std::floor(fx), y0 = std::floor(fy);
  const double ax = fx - x0, ay = fy - y0;
  // Clamped as doubles first: an authored TEXCOORD_1 may lie far outside [0, 1] (or be huge), and
  // converting an out-of-range double to int is undefined.
  auto clamp = [res](double v) { return static_cast<std::uint32_t>(std::clamp(v, 0.0, static_cast<double>(res - 1))); };
  const std::uint32_t xa = clamp(x0), xb = clamp(x0 + 1), ya = clamp(y0), yb = clamp(y0 + 1);
  const auto r = static_cast<std::uint32_t>(res);
  return {{ya * r + xa, ya * r + xb, yb * r + xa, yb * r + xb},
          {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay}};
}

double luminance(const float* p) { return 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]; }

double lookup(const std::vector<float>& rgba, const Footprint& f) {
  double v = 0;
  for (int i = 0; i < 4; ++i) v += f.weight[i] * luminance(&rgba[std::size_t{f.texel[i]} * 4]);
  return v;
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const auto k = static_cast<std::size_t>(q * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

}  // namespace

std::vector<SeamEdge> find_smooth_seams(const Scene& scene, const Atlas& atlas, const std::vector<std::uint8_t>& face_is_back) {
  // Endpoints are welded on a grid of 1e-7 of the scene's size: glTF splits a vertex where its
  // UVs or normals differ, so the two sides of a seam are different vertices at one position.
  const double step = std::max(scene.diagonal(), 1e-30) * 1e-7;
  auto key_of = [step](Vec3 p) {
    return PointKey{std::llround(p.x / step), std::llround(p.y / step), std::llround(p.z / step)};
  };
  std::vector<EdgeUse> uses;
  uses.reserve(scene.triangles.size() * 3);
  for (std::size_t t = 0; t < scene.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      PointKey p = key_of(scene.triangles[t].position[k]), q = key_of(scene.triangles[t].position[(k + 1) % 3]);
      if (q < p) std::swap(p, q);
      uses.push_back({{p[0], p[1], p[2], q[0], q[1], q[2]}, static_cast<std::uint32_t>(t), k});
    }
  std::sort(uses.begin(), uses.end(), [](const EdgeUse& a, const EdgeUse& b) {
    return a.key != b.key ? a.key < b.key : a.triangle < b.triangle;
  });

  const double same_uv = 0.01 / atlas.resolution;  // a hundredth of a texel
  auto side = [&](std::uint32_t t) { return !face_is_back.empty() && face_is_back[t] ? -1.0 : 1.0; };
  std::vector<SeamEdge> seams;
  for (std::size_t i = 0; i < uses.size();) {
    std::size_t j = i;
    while (j < uses.size() && uses[j].key == uses[i].key) ++j;
    if (j - i == 2 && uses[i].triangle != uses[i + 1].triangle) {
      const EdgeUse& a = uses[i];
      const EdgeUse& b = uses[i + 1];
      const Triangle& ta = scene.triangles[a.triangle];
      const Triangle& tb = scene.triangles[b.triangle];
      // P is a's corner `corner`; find it among b's two corners on the edge.
      const int a_p = a.corner, a_q = (a.corner + 1) % 3;
      int b_p = b.corner, b_q = (b.corner + 1) % 3;
      if (key_of(tb.position[b_p]) != key_of(ta.position[a_p])) std::swap(b_p, b_q);
      const auto& uv_a = atlas.uv[a.triangle];
      const auto& uv_b = atlas.uv[b.triangle];
      const bool uv_jumps = length(uv_a[a_p] - uv_b[b_p]) > same_uv || length(uv_a[a_q] - uv_b[b_q]) > same_uv;
      bool smooth = false;
      if (ta.has_normals && tb.has_normals) {
        const double sa = side(a.triangle), sb = side(b.triangle);
        smooth = dot(ta.shading_normal[a_p] * sa, tb.shading_normal[b_p] * sb) >= kSameShadingNormal &&
                 dot(ta.shading_normal[a_q] * sa, tb.shading_normal[b_q] * sb) >= kSameShadingNormal;
      } else {
        smooth = dot(ta.normal() * side(a.triangle), tb.normal() * side(b.triangle)) >= kCoplanar;
      }
      if (uv_jumps && smooth) seams.push_back({a.triangle, b.triangle, uv_a[a_p], uv_a[a_q], uv_b[b_p], uv_b[b_q]});
    }
    i = j;
  }
  return seams;
}

SeamStitch stitch_seams(std::vector<float>& rgba, int res, const std::vector<SeamEdge>& seams) {
  SeamStitch stats;
  stats.edges = seams.size();
  if (seams.empty()) return stats;

  // The samples' footprints on both sides, and the texels they touch as unknowns.
  std::vector<std::pair<Footprint, Footprint>> samples;
  for (const SeamEdge& s : seams) {
    const double texels = std::max(length(s.a_q - s.a_p), length(s.b_q - s.b_p)) * res;
    const int n = std::max(2, static_cast<int>(std::ceil(texels * kSamplesPerTexel)));
    for (int i = 0; i < n; ++i) {
      const double t = (i + 0.5) / n;
      samples.emplace_back(footprint(s.a_p + (s.a_q - s.a_p) * t, res), footprint(s.b_p + (s.b_q - s.b_p) * t, res));
    }
  }
  stats.samples = samples.size();
  std::unordered_map<std::uint32_t, int> unknown;
  std::vector<std::uint32_t> texel_of;
  auto index_of = [&](std::uint32_t texel) {
    auto [it, added] = unknown.try_emplace(texel, static_cast<int>(texel_of.size()));
    if (added) texel_of.push_back(texel);
    return it->second;
  };
  for (const auto& [a, b] : samples)
    for (int k = 0; k < 4; ++k) index_of(a.texel[k]), index_of(b.texel[k]);
  const int n = static_cast<int>(texel_of.size());
  stats.texels_solved = texel_of.size();

  double covered_sum = 0;
  std::size_t covered_count = 0;
  for (std::size_t p = 0; p < rgba.size() / 4; ++p)
    if (rgba[p * 4 + 3] > 0) covered_sum += luminance(&rgba[p * 4]), ++covered_count;
  const double covered_mean = covered_count ? covered_sum / static_cast<double>(covered_count) : 0;

  auto differences = [&](double* median, double* p95, double* largest) {
    std::vector<double> d;
    for (const auto& [a, b] : samples) {
      const double la = lookup(rgba, a), lb = lookup(rgba, b), mean = 0.5 * (la + lb);
      if (mean > 1e-3 * covered_mean && mean > 0) d.push_back(std::abs(la - lb) / mean);
    }
    *median = quantile(d, 0.5), *p95 = quantile(d, 0.95);
    *largest = d.empty() ? 0 : *std::max_element(d.begin(), d.end());
  };
  differences(&stats.before_median, &stats.before_p95, &stats.before_max);

  // (D + lambda R^T R) x = D x0, one solve per channel with one factorisation; R has a row per
  // sample: lookup_a - lookup_b.
  std::vector<Eigen::Triplet<double>> r_entries;
  r_entries.reserve(samples.size() * 8);
  for (std::size_t s = 0; s < samples.size(); ++s) {
    const auto& [a, b] = samples[s];
    for (int k = 0; k < 4; ++k) {
      r_entries.emplace_back(static_cast<int>(s), unknown[a.texel[k]], a.weight[k]);
      r_entries.emplace_back(static_cast<int>(s), unknown[b.texel[k]], -b.weight[k]);
    }
  }
  Eigen::SparseMatrix<double> r(static_cast<int>(samples.size()), n);
  r.setFromTriplets(r_entries.begin(), r_entries.end());
  const Eigen::SparseMatrix<double> seam_terms = Eigen::SparseMatrix<double>(r.transpose() * r) * kSeamWeight;
  std::vector<float> before(rgba);
  // The unconstrained minimum can ring: where a seam asks a lookup half made of dilated texels
  // for a value, a dilated texel may go far below the darker side (even below 0) and the covered
  // one beside it far above the brighter side, a dark outline round a bright chart. So each
  // texel keeps within the range of the lookups it took part in, both sides' as solved: where the
  // solution leaves that range the texel is pinned at the bound it crossed and the channel solved
  // again, a few rounds of an active set.
  Eigen::VectorXd initial_weight(n);
  for (int i = 0; i < n; ++i) initial_weight[i] = rgba[std::size_t{texel_of[i]} * 4 + 3] > 0 ? kCoveredWeight : kDilatedWeight;
  std::vector<Eigen::Triplet<double>> diagonal;
  for (int i = 0; i < n; ++i) diagonal.emplace_back(i, i, initial_weight[i]);
  Eigen::SparseMatrix<double> weights(n, n);
  weights.setFromTriplets(diagonal.begin(), diagonal.end());
  const Eigen::SparseMatrix<double> system = seam_terms + weights;
  // The first round's system is every channel's, so it is factorised once. Pinning changes only
  // the diagonal, so a later round's system keeps the pattern: its ordering is computed once.
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> unpinned(system), pinned;
  if (unpinned.info() != Eigen::Success) return stats;  // cannot happen (the weights make it definite): leave the image as it was
  bool pinned_analysed = false;
  for (int c = 0; c < 3; ++c) {
    Eigen::VectorXd lowest = Eigen::VectorXd::Constant(n, 1e300), highest = Eigen::VectorXd::Constant(n, -1e300);
    for (const auto& [a, b] : samples) {
      double la = 0, lb = 0;
      for (int k = 0; k < 4; ++k) la += a.weight[k] * before[std::size_t{a.texel[k]} * 4 + c], lb += b.weight[k] * before[std::size_t{b.texel[k]} * 4 + c];
      for (const Footprint* f : {&a, &b})
        for (int k = 0; k < 4; ++k) {
          const int i = unknown[f->texel[k]];
          lowest[i] = std::min({lowest[i], la, lb});
          highest[i] = std::max({highest[i], la, lb});
        }
    }
    Eigen::VectorXd weight = initial_weight, target(n);
    for (int i = 0; i < n; ++i) target[i] = before[std::size_t{texel_of[i]} * 4 + c];
    Eigen::VectorXd x = unpinned.solve(Eigen::VectorXd(weight.cwiseProduct(target)));
    for (int round = 1; round <= kBoundRounds; ++round) {
      bool outside = false;
      for (int i = 0; i < n; ++i) {
        if (weight[i] == kPinnedWeight) continue;
        if (x[i] < lowest[i]) weight[i] = kPinnedWeight, target[i] = lowest[i], outside = true;
        else if (x[i] > highest[i]) weight[i] = kPinnedWeight, target[i] = highest[i], outside = true;
      }
      if (!outside || round == kBoundRounds) break;
      Eigen::SparseMatrix<double> bounded = system;
      for (int i = 0; i < n; ++i) bounded.coeffRef(i, i) += weight[i] - initial_weight[i];
      if (!pinned_analysed) pinned.analyzePattern(bounded), pinned_analysed = true;
      pinned.factorize(bounded);
      if (pinned.info() != Eigen::Success) break;  // as above: keep the last x, clamped below
      x = pinned.solve(Eigen::VectorXd(weight.cwiseProduct(target)));
    }
    for (int i = 0; i < n; ++i)
      rgba[std::size_t{texel_of[i]} * 4 + c] = static_cast<float>(std::clamp(x[i], std::max(lowest[i], 0.0), std::max(highest[i], 0.0)));
  }
  for (int i = 0; i < n; ++i) {
    const std::size_t p = texel_of[i];
    if (!(rgba[p * 4 + 3] > 0)) continue;
    const double change = std::abs(luminance(&rgba[p * 4]) - luminance(&before[p * 4]));
    if (change > 1e-6 * covered_mean) ++stats.covered_texels_changed;
    if (covered_mean > 0) stats.largest_covered_change = std::max(stats.largest_covered_change, change / covered_mean);
  }
  differences(&stats.after_median, &stats.after_p95, &stats.after_max);
  return stats;
}

}  // namespace radbake
