#pragma once
// Ground-truth RGB-D sequences for testing TSDF fusion, raycasting, marching cubes and ICP
// tracking: scenes made of analytic signed distance functions in world coordinates, rendered by
// sphere tracing into proto::Frame depth + colour (optionally with the Kinect v1 noise model),
// camera trajectories looking at a target, and the small pose algebra the tests need.
//
// Conventions: metres and radians; world z is up in every builder here (floors are z = 0);
// camera axes as OpenCV (x right, y down, z forward); poses are row-major 4x4 T_world_camera.
// Signed distances are negative inside. Every computation is in double.
//
// Unlike tests/support/scenes.hpp (surfaces in the camera frame), everything here lives in the
// world frame; the primitive names carry an Sdf suffix so that both headers can be included in
// one translation unit and linked into one binary.

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "mesh/arrays.hpp"
#include "mesh/metrics.hpp"
#include "proto/frame.hpp"

namespace fusion::test {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<double, 9>;  // row-major 3x3
using Rgb = std::array<std::uint8_t, 3>;

inline constexpr Mat3 kIdentity3{1, 0, 0, 0, 1, 0, 0, 0, 1};

// A deterministic surface colour as a function of the world position: solid, smooth stripes
// (a sine blend of `a` and `b` along `direction`, continuous, so fusion averages it without
// flicker) or a 3D checker of `period`-sized cells (sharp edges, for colour-edge tests).
struct Pattern {
  enum class Kind { kSolid, kStripes, kChecker };
  Kind kind = Kind::kStripes;
  Rgb a{200, 90, 60};
  Rgb b{70, 150, 210};
  double period = 0.1;      // metres: one full stripe cycle, or one checker cell
  Vec3 direction{1, 2, 3};  // stripes vary along this (need not be unit); generic by default
  Rgb at(const Vec3& p) const;
};

// One primitive: a signed distance (negative inside) in world coordinates and a colour. The
// distance must be exact or at least a lower bound of the true one (1-Lipschitz) for sphere
// tracing to be correct; every primitive here is exact.
class Sdf {
 public:
  explicit Sdf(const Pattern& pattern = {}) : pattern_(pattern) {}
  virtual ~Sdf() = default;

  virtual double distance(const Vec3& p) const = 0;
  // The colour at (or near) p; the default evaluates pattern().
  virtual Rgb color(const Vec3& p) const { return pattern_.at(p); }
  // The unit outward normal at p: the gradient of distance(); the default takes central
  // differences with a 1e-6 m step.
  virtual Vec3 normal(const Vec3& p) const;

  const Pattern& pattern() const { return pattern_; }
  void set_pattern(const Pattern& pattern) { pattern_ = pattern; }

 private:
  Pattern pattern_;
};

// The half space behind the plane through `point` with normal `normal` (pointing out of the
// solid, towards the free side).
class PlaneSdf : public Sdf {
 public:
  PlaneSdf(const Vec3& point, const Vec3& normal, const Pattern& pattern = {});
  double distance(const Vec3& p) const override;
  Vec3 normal(const Vec3&) const override { return n_; }

 private:
  Vec3 point_, n_;
};

class SphereSdf : public Sdf {
 public:
  SphereSdf(const Vec3& center, double radius, const Pattern& pattern = {});
  double distance(const Vec3& p) const override;
  Vec3 normal(const Vec3& p) const override;

 private:
  Vec3 c_;
  double r_;
};

// A box of half extents `half` centred at `center`, its axes the columns of `rotation`
// (world-from-box; identity = axis-aligned). Exact distance inside and outside.
class BoxSdf : public Sdf {
 public:
  BoxSdf(const Vec3& center, const Vec3& half, const Mat3& rotation = kIdentity3,
         const Pattern& pattern = {});
  double distance(const Vec3& p) const override;

 private:
  Vec3 c_, h_;
  Mat3 r_;
};

// A torus around `axis` through `center`: the points at distance `minor` from the circle of
// radius `major` in the plane through `center` normal to `axis`.
class TorusSdf : public Sdf {
 public:
  TorusSdf(const Vec3& center, const Vec3& axis, double major, double minor,
           const Pattern& pattern = {});
  double distance(const Vec3& p) const override;
  Vec3 normal(const Vec3& p) const override;

 private:
  Vec3 c_, axis_;
  double major_, minor_;
};

// A closed triangle mesh (watertight, consistently oriented; either orientation, the sign of the
// enclosed volume decides which side is inside). The magnitude is the exact distance to the
// nearest triangle (mesh::TriangleIndex); the sign comes from the angle-weighted pseudonormal of
// the nearest feature (Baerentzen & Aanaes 2005): the face normal when the closest point is inside
// a face, the sum of the two face normals on an edge, the angle-weighted sum around a vertex.
// Unlike the nearest face's normal alone, that is right for every query near sharp and concave
// edges and corners, and it costs one BVH query (a winding-number test would cost O(faces)).
// Vertices are welded by exact position first, so a triangle soup (STL) works too. With vertex
// colours in the mesh, color() interpolates them at the closest point; otherwise the pattern.
// Throws std::invalid_argument for a mesh without faces or with bad indices (TriangleIndex), one
// that is not closed or not consistently oriented (an edge used unequally often in its two
// directions) and one that encloses no volume.
class MeshSdf : public Sdf {
 public:
  explicit MeshSdf(const mesh::Arrays& closed_mesh, const Pattern& pattern = {});
  double distance(const Vec3& p) const override;
  Rgb color(const Vec3& p) const override;

 private:
  struct Face {
    std::array<Vec3, 3> corner;
    std::array<Vec3, 3> vertex_normal;  // pseudonormals of the corners
    std::array<Vec3, 3> edge_normal;    // of edges (0,1), (1,2), (2,0)
    Vec3 normal;                        // unit; zero for a degenerate face
  };
  // The signed distance and the barycentric coordinates of the closest point.
  double query(const Vec3& p, std::uint32_t* face, Vec3* bary) const;

  mesh::TriangleIndex index_;
  std::vector<Face> faces_;
  std::vector<std::array<Rgb, 3>> colors_;  // per face corner, empty without vertex colours
};

// A union of primitives (minimum of their distances). Primitives are shared and immutable, so
// scenes are cheap to copy and safe to render from several threads.
class Scene {
 public:
  Scene& add(std::shared_ptr<const Sdf> sdf);
  // min over the primitives; +infinity for an empty scene.
  double distance(const Vec3& p) const;
  // The unit normal of the primitive nearest p (no blending across creases); {0, 0, 0} if empty.
  Vec3 normal(const Vec3& p) const;
  // The colour of the primitive nearest p; {0, 0, 0} if empty.
  Rgb color(const Vec3& p) const;

  std::size_t size() const { return sdfs_.size(); }
  const std::vector<std::shared_ptr<const Sdf>>& primitives() const { return sdfs_; }

 private:
  const Sdf* nearest(const Vec3& p, double* d) const;
  std::vector<std::shared_ptr<const Sdf>> sdfs_;
};

// A room corner: the floor z = 0 and the walls x = 0 and y = 0 (infinite planes; free space is
// the octant x, y, z > 0), a box rotated 25 degrees about z standing on the floor and a sphere
// resting on it, all within 0.65 m of the corner and differently coloured. Three orthogonal planes
// plus two objects constrain all six degrees of freedom of point-to-plane ICP.
Scene room();
// A view of room(): from (0.9, 0.9, 0.7), 1.45 m from the corner, looking at (0.2, 0.2, 0.15)
// (nearly along the diagonal). With a 62 x 49 degree field of view (320x240, f = 262.5) the image
// is all surface, 0.75-1.45 m away, and all five primitives are in it.
proto::Pose room_camera();
// One sphere; the defaults sit 1 m in front of a camera at the identity pose.
Scene sphere_scene(const Vec3& center = {0, 0, 1}, double radius = 0.25);
// One plane; the defaults are the fronto-parallel plane z = 1 facing a camera at the identity.
Scene plane_scene(const Vec3& point = {0, 0, 1}, const Vec3& normal = {0, 0, -1});
// A closed axis-aligned box mesh of 12 outward-facing (counter-clockwise seen from outside)
// triangles and 8 vertices, for MeshSdf and mesh comparisons.
mesh::Arrays box_mesh(const Vec3& center, const Vec3& half);

// How render() turns the scene into a frame. The noise follows Nguyen, Izadi & Lovell,
// "Modeling Kinect Sensor Noise for Improved 3D Reconstruction and Tracking" (3DIMPVT 2012), with
// theta the angle between the surface normal and the ray:
//   lateral: the sample is taken at (u, v) + N(0, sigma_L^2) per axis, with
//            sigma_L = 0.8 + 0.035 theta / (pi/2 - theta) pixels, theta of the surface seen at
//            (u, v) (0 where that ray misses; clamped to 89 degrees, so sigma_L <= 3.9 px);
//   axial:   z += N(0, sigma_z^2), sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 metres, plus
//            0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2 for theta > 60 degrees, with z and
//            theta of the jittered sample;
//   grazing: jittered samples with theta > max_incidence_deg are dropped.
// The noise is deterministic given `seed` (std::mt19937_64, three normal draws per pixel in
// row-major order, whether the pixel hits or not).
struct RenderOptions {
  float depth_scale = 5000.0f;  // raw units per metre; raw = round(z * depth_scale)
  double min_depth = 0.3;       // metres (camera z); depths outside [min, max] become 0
  double max_depth = 4.0;
  bool noise = false;               // the Kinect v1 noise model above
  std::uint64_t seed = 1;           // for the noise
  double max_incidence_deg = 75.0;  // with noise: drop samples seen more obliquely than this
  // Round z to the Kinect v1's 11-bit disparity steps, with or without noise (after it):
  // raw = round((1/z - 3.3309495161)/(-0.0030711016)), z = 1/(-0.0030711016 raw + 3.3309495161);
  // one step is about 3 mm at 1 m and 12 mm at 2 m.
  bool quantize_disparity = false;
  // Sphere-tracing steps per ray (then a miss). Rays that pass an edge and run along a face
  // nearly parallel to them (silhouettes of boxes) need about (1/angle) ln(range) steps: 256 loses
  // the background within a quarter pixel of such edges, 1024 keeps it.
  int max_steps = 1024;
};

// Renders one frame: per pixel a ray from the camera centre through the pixel centre, sphere
// traced to |d| < 1e-6 m (steps of at least 1e-4 of the depth; a sign change is bracketed and
// solved by false position) and refined by Newton steps along the ray, so exact primitives give
// depth to about 1e-10 m; features thinner than 1e-4 of their depth can be missed.
// depth = round(z * depth_scale), z the camera-frame depth (not the ray length); 0 for a miss, a
// depth outside [min_depth, max_depth], a dropped sample or a raw value beyond 65535. color = the
// scene's colour at the hit, and 0 exactly where depth is 0. The frame carries the intrinsics,
// depth_scale, timestamp 0 and T_world_camera. Rows are traced on up to 8 threads; the result
// does not depend on their number.
proto::Frame render(const Scene& scene, const proto::Intrinsics& K,
                    const proto::Pose& T_world_camera, const RenderOptions& options = {});

// The same depth in float metres, before the depth_scale quantisation (noise, disparity steps
// and the depth range as in render()); 0 where render() writes 0 for other reasons.
std::vector<float> render_depth_m(const Scene& scene, const proto::Intrinsics& K,
                                  const proto::Pose& T_world_camera,
                                  const RenderOptions& options = {});

// The exact camera-frame depth z of the first surface along the ray through the (sub)pixel
// (u, v), no noise and no depth range; 0 when the ray hits nothing within 100 m.
double true_depth(const Scene& scene, const proto::Intrinsics& K, const proto::Pose& T_world_camera,
                  double u, double v);

// Renders every pose; frame i has timestamp i / 30 s, its pose as T_world_camera and noise seed
// options.seed + i (independent noise per frame, reproducible per sequence).
std::vector<proto::Frame> render_sequence(const Scene& scene, const proto::Intrinsics& K,
                                          const std::vector<proto::Pose>& poses,
                                          const RenderOptions& options = {});

// A camera at `eye` looking at `target`: z axis towards the target, x to the right and y down
// as seen with `up` pointing up (y is the negated `up` made orthogonal to z). Where `up` is
// (nearly) parallel to the viewing direction, the world axis least aligned with it is used.
// Throws std::invalid_argument when eye == target.
proto::Pose look_at(const Vec3& eye, const Vec3& target, const Vec3& up = {0, 0, 1});

// n cameras on the horizontal circle of `radius` around `center`, `height` above it, at angles
// start_angle .. end_angle (radians about +z from +x, both ends included; n = 1 gives
// start_angle), each looking at `center` with z up. For a closed loop without a repeated pose
// pass end_angle = start_angle + 2 pi (n - 1) / n. Throws std::invalid_argument for n < 1.
std::vector<proto::Pose> orbit(const Vec3& center, double radius, double height, int n,
                               double start_angle = 0, double end_angle = 6.283185307179586);

// n cameras evenly spaced from `from` to `to` (both included), each looking at `target`, z up.
// Throws std::invalid_argument for n < 1 or a camera at the target.
std::vector<proto::Pose> line(const Vec3& from, const Vec3& to, const Vec3& target, int n);

// Pose algebra on row-major 4x4 rigid transforms.
proto::Pose identity_pose();
proto::Pose compose(const proto::Pose& a, const proto::Pose& b);  // a * b
proto::Pose inverse(const proto::Pose& p);                        // rigid inverse
Vec3 transform(const proto::Pose& p, const Vec3& x);              // R x + t
Mat3 rotation(const proto::Pose& p);
Vec3 translation(const proto::Pose& p);
proto::Pose make_pose(const Mat3& rotation, const Vec3& translation);
// The rotation by `angle` radians about `axis` (need not be unit; Rodrigues).
Mat3 axis_angle(const Vec3& axis, double angle);
proto::Pose from_axis_angle(const Vec3& axis, double angle, const Vec3& translation = {0, 0, 0});
// The angle of the relative rotation a^-1 b in degrees, in [0, 180], accurate near 0 too.
double rotation_angle_deg(const proto::Pose& a, const proto::Pose& b);
// The distance between the two translations (camera centres) in metres.
double translation_distance(const proto::Pose& a, const proto::Pose& b);
// The pixel (u, v) and camera-frame depth z where world point x projects (z <= 0: behind).
Vec3 project(const proto::Intrinsics& K, const proto::Pose& T_world_camera, const Vec3& x);

}  // namespace fusion::test
