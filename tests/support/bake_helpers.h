// Small helpers shared by the solver tests.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "bake.h"
#include "gltf_builder.h"

namespace radbake::test {

inline BakeResult bake_scene(const SceneBuilder& builder, const std::vector<std::string>& settings) {
  return bake(builder.load(), parse_settings(settings));
}

// Sum over the elements that `select` accepts of H * A, channel `c`: the power they receive.
inline double received_power(const BakeResult& r, const std::function<bool(std::size_t)>& select, int c = 0) {
  double sum = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i)
    if (select(i)) sum += r.solution.irradiance[3 * i + c] * r.elements.area[i];
  return sum;
}

}  // namespace radbake::test
