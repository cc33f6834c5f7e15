#include "ray_scene.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include <embree3/rtcore.h>

namespace radbake {

RayScene::RayScene(const Scene& scene) : origin_((scene.bounds_min + scene.bounds_max) * 0.5) {
  device_ = rtcNewDevice("threads=0");
  if (!device_) throw std::runtime_error("Embree: rtcNewDevice failed");
  scene_ = rtcNewScene(device_);
  RTCGeometry geometry = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
  const std::size_t n = scene.triangles.size();
  auto* vertices = static_cast<float*>(
      rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), n * 3));
  auto* indices = static_cast<unsigned*>(
      rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), n));
  for (std::size_t t = 0; t < n; ++t)
    for (int k = 0; k < 3; ++k) {
      const Vec3 p = scene.triangles[t].position[k] - origin_;
      vertices[(t * 3 + k) * 3 + 0] = static_cast<float>(p.x);
      vertices[(t * 3 + k) * 3 + 1] = static_cast<float>(p.y);
      vertices[(t * 3 + k) * 3 + 2] = static_cast<float>(p.z);
      indices[t * 3 + k] = static_cast<unsigned>(t * 3 + k);
    }
  rtcCommitGeometry(geometry);
  rtcSetSceneFlags(scene_, RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION);  // crossed() collects every hit
  rtcAttachGeometry(scene_, geometry);
  rtcReleaseGeometry(geometry);
  rtcCommitScene(scene_);
  if (rtcGetDeviceError(device_) != RTC_ERROR_NONE) {
    rtcReleaseScene(scene_);
    rtcReleaseDevice(device_);
    throw std::runtime_error("Embree: scene build failed");
  }
}

RayScene::~RayScene() {
  if (scene_) rtcReleaseScene(scene_);
  if (device_) rtcReleaseDevice(device_);
}

bool RayScene::occluded(Vec3 from, Vec3 to) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRay ray{};
  const Vec3 o = from - origin_, d = to - from;
  ray.org_x = static_cast<float>(o.x), ray.org_y = static_cast<float>(o.y), ray.org_z = static_cast<float>(o.z);
  ray.dir_x = static_cast<float>(d.x), ray.dir_y = static_cast<float>(d.y), ray.dir_z = static_cast<float>(d.z);
  ray.tnear = 0;
  ray.tfar = 1.0f - 1e-5f;
  ray.mask = 0xFFFFFFFFu;
  rtcOccluded1(scene_, &context, &ray);
  return ray.tfar < 0;  // Embree sets tfar to -inf on a hit
}

RayScene::Hit RayScene::first_hit(Vec3 from, Vec3 d, double near, double far) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit hit{};
  const Vec3 o = from - origin_;
  hit.ray.org_x = static_cast<float>(o.x), hit.ray.org_y = static_cast<float>(o.y), hit.ray.org_z = static_cast<float>(o.z);
  hit.ray.dir_x = static_cast<float>(d.x), hit.ray.dir_y = static_cast<float>(d.y), hit.ray.dir_z = static_cast<float>(d.z);
  hit.ray.tnear = static_cast<float>(near);
  hit.ray.tfar = static_cast<float>(far);
  hit.ray.mask = 0xFFFFFFFFu;
  hit.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(scene_, &context, &hit);
  if (hit.hit.geomID == RTC_INVALID_GEOMETRY_ID) return {};
  return {.triangle = static_cast<int>(hit.hit.primID), .distance = hit.ray.tfar};
}

namespace {

// An intersect context that records every hit and rejects it, so traversal goes on to the next.
struct CollectingContext {
  RTCIntersectContext base;
  std::vector<int>* triangles;
};

void collect_hit(const RTCFilterFunctionNArguments* args) {
  auto* context = reinterpret_cast<CollectingContext*>(args->context);
  for (unsigned k = 0; k < args->N; ++k) {
    if (args->valid[k] == 0) continue;
    context->triangles->push_back(static_cast<int>(RTCHitN_primID(args->hit, args->N, k)));
    args->valid[k] = 0;
  }
}

}  // namespace

std::vector<int> RayScene::crossed(Vec3 from, Vec3 d, double near) const {
  std::vector<int> triangles;
  CollectingContext context;
  rtcInitIntersectContext(&context.base);
  context.base.filter = collect_hit;
  context.triangles = &triangles;
  RTCRayHit hit{};
  const Vec3 o = from - origin_;
  hit.ray.org_x = static_cast<float>(o.x), hit.ray.org_y = static_cast<float>(o.y), hit.ray.org_z = static_cast<float>(o.z);
  hit.ray.dir_x = static_cast<float>(d.x), hit.ray.dir_y = static_cast<float>(d.y), hit.ray.dir_z = static_cast<float>(d.z);
  hit.ray.tnear = static_cast<float>(near);
  hit.ray.tfar = 1e30f;
  hit.ray.mask = 0xFFFFFFFFu;
  hit.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(scene_, &context.base, &hit);
  std::sort(triangles.begin(), triangles.end());
  triangles.erase(std::unique(triangles.begin(), triangles.end()), triangles.end());
  return triangles;
}

std::string RayScene::device_name() const {
  return "cpu (Embree " + std::to_string(RTC_VERSION_MAJOR) + "." + std::to_string(RTC_VERSION_MINOR) + ")";
}

}  // namespace radbake
