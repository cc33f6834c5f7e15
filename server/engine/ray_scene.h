// Embree over a scene's triangles, for the CPU work that traces rays: the reference solver's
// visibility and the sidedness test (sidedness.h).
//
// Embree holds float positions relative to the centre of the scene's bounds, so a scene far from
// the world origin keeps the precision it would have at the origin; callers pass world space.
#pragma once

#include <string>
#include <vector>

#include "math.h"
#include "scene.h"

struct RTCDeviceTy;
struct RTCSceneTy;

namespace radbake {

class RayScene {
 public:
  explicit RayScene(const Scene& scene);
  ~RayScene();
  RayScene(const RayScene&) = delete;
  RayScene& operator=(const RayScene&) = delete;

  // Whether a triangle blocks the segment from `from` to `to` (the last 1e-5 of it left out, so
  // a point on a surface does not occlude itself).
  bool occluded(Vec3 from, Vec3 to) const;

  struct Hit {
    int triangle = -1;  // index into Scene::triangles; -1: nothing within range
    double distance = 0;
  };
  // The first triangle the ray from `from` along unit `d` meets between `near` and `far`.
  Hit first_hit(Vec3 from, Vec3 d, double near, double far) const;

  // Every triangle the ray from `from` along unit `d` crosses beyond `near`, each once, in no
  // particular order; coincident triangles (two solids touching face to face) are all listed.
  std::vector<int> crossed(Vec3 from, Vec3 d, double near) const;

  std::string device_name() const;

 private:
  Vec3 origin_;
  RTCDeviceTy* device_ = nullptr;
  RTCSceneTy* scene_ = nullptr;
};

}  // namespace radbake
