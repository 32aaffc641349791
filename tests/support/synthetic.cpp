#include "tests/support/synthetic.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <utility>

namespace fusion::test {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();

// Sphere tracing stops at |d| below this; Newton steps then refine the hit.
constexpr double kHitEps = 1e-6;
// The smallest step, relative to the depth: it bounds the steps of rays that approach a surface
// at a grazing angle. Features thinner than this along a ray (0.1 mm at 1 m) can be missed.
constexpr double kMinStepRel = 1e-4;
// A ray that ran out of steps (grazing) is still refined when it got this close.
constexpr double kRescueEps = 1e-4;
// Newton steps along the ray; larger corrections are not trusted.
constexpr int kNewtonSteps = 4;
constexpr double kMaxNewtonStep = 1e-2;
// true_depth() traces this far, with this many steps.
constexpr double kTrueDepthMax = 100.0;
constexpr int kTrueDepthSteps = 4096;
// Central-difference step of Sdf::normal().
constexpr double kGradientStep = 1e-6;
// The lateral noise uses theta clamped to this (sigma_L <= 3.9 px), so that a grazing ray at (u, v)
// cannot send its sample across the image.
constexpr double kMaxLateralTheta = 89.0 * kPi / 180.0;
// Kinect v1 disparity-to-depth: z = 1 / (kDisparityA * raw + kDisparityB).
constexpr double kDisparityA = -0.0030711016;
constexpr double kDisparityB = 3.3309495161;
constexpr unsigned kMaxThreads = 8;

Vec3 add(const Vec3& a, const Vec3& b) {
  return {a[0] + b[0], a[1] + b[1], a[2] + b[2]};
}
Vec3 sub(const Vec3& a, const Vec3& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
Vec3 scale(const Vec3& a, double s) {
  return {a[0] * s, a[1] * s, a[2] * s};
}
double dot(const Vec3& a, const Vec3& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const Vec3& a) {
  return std::sqrt(dot(a, a));
}
// a / |a|, or {0, 0, 0} for a zero vector.
Vec3 normalized(const Vec3& a) {
  const double n = norm(a);
  return n > 0 ? scale(a, 1.0 / n) : Vec3{0, 0, 0};
}
bool finite(const Vec3& a) {
  return std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]);
}
Vec3 mul(const Mat3& m, const Vec3& x) {
  return {m[0] * x[0] + m[1] * x[1] + m[2] * x[2], m[3] * x[0] + m[4] * x[1] + m[5] * x[2],
          m[6] * x[0] + m[7] * x[1] + m[8] * x[2]};
}
Vec3 mul_transposed(const Mat3& m, const Vec3& x) {
  return {m[0] * x[0] + m[3] * x[1] + m[6] * x[2], m[1] * x[0] + m[4] * x[1] + m[7] * x[2],
          m[2] * x[0] + m[5] * x[1] + m[8] * x[2]};
}

std::uint8_t channel(double v) {
  return static_cast<std::uint8_t>(std::clamp(std::round(v), 0.0, 255.0));
}

// Unit `v`, or throws naming `what`.
Vec3 unit_or_throw(const Vec3& v, const char* what) {
  if (!finite(v) || !(norm(v) > 0)) {
    throw std::invalid_argument(std::string(what) + ": must be a finite non-zero vector");
  }
  return normalized(v);
}

void check_finite(const Vec3& v, const char* what) {
  if (!finite(v)) throw std::invalid_argument(std::string(what) + ": must be finite");
}

void check_positive(double x, const char* what) {
  if (!(x > 0) || !std::isfinite(x)) {
    throw std::invalid_argument(std::string(what) + ": must be positive and finite");
  }
}

// Distance from p to the segment ab.
double segment_distance(const Vec3& p, const Vec3& a, const Vec3& b) {
  const Vec3 ab = sub(b, a);
  const double len2 = dot(ab, ab);
  double t = len2 > 0 ? dot(sub(p, a), ab) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  return norm(sub(p, add(a, scale(ab, t))));
}

// --- sphere tracing --------------------------------------------------------------------------

// The first surface along the ray o + z dir, z being the camera depth (dir's camera-frame z
// component is 1).
struct Hit {
  double z = 0;
  Vec3 point{};
  Vec3 normal{};
  double theta = 0;  // angle between the normal and the ray, radians, in [0, pi/2]
};

// The root of f in [a, b], where fa = f(a) and fb = f(b) have opposite signs (or one is 0):
// false position with the Illinois modification, to |f| < 1e-14 or a bracket of 1e-13 m.
template <typename F>
double bracketed_root(const F& f, double a, double fa, double b, double fb) {
  int side = 0;
  double z = b, fz = fb;
  for (int i = 0; i < 100; ++i) {
    if (std::abs(fz) < 1e-14 || b - a < 1e-13) break;
    z = (a * fb - b * fa) / (fb - fa);
    if (!(z > a && z < b)) z = 0.5 * (a + b);
    fz = f(z);
    if ((fz > 0) == (fb > 0)) {
      b = z;
      fb = fz;
      if (side == -1) fa *= 0.5;
      side = -1;
    } else {
      a = z;
      fa = fz;
      if (side == 1) fb *= 0.5;
      side = 1;
    }
  }
  return z;
}

bool trace(const Scene& scene, const Vec3& o, const Vec3& dir, double z_max, int max_steps,
           Hit* hit) {
  const double len = norm(dir);
  auto at = [&](double z) { return scene.distance(add(o, scale(dir, z))); };
  double z = 0;
  double d = scene.distance(o);
  bool converged = false;
  for (int i = 0; i < max_steps; ++i) {
    if (std::abs(d) < kHitEps) {
      converged = true;
      break;
    }
    // A step of |d| never crosses a surface (exact or lower-bound distances, from outside or
    // inside); the minimum step may, and the sign change then brackets the hit.
    const double z_next = z + std::max(std::abs(d) / len, kMinStepRel * z);
    if (!(z_next <= z_max)) return false;
    const double d_next = at(z_next);
    if ((d_next > 0) != (d > 0)) {
      z = bracketed_root(at, z, d, z_next, d_next);
      d = at(z);
      converged = true;
      break;
    }
    z = z_next;
    d = d_next;
  }
  if (!converged && !(std::abs(d) < kRescueEps)) return false;

  // Newton along the ray: d(z) is linear near a hit with slope grad . dir.
  for (int k = 0; k < kNewtonSteps && std::abs(d) > 1e-14; ++k) {
    const double slope = dot(scene.normal(add(o, scale(dir, z))), dir);
    if (!(std::abs(slope) > 1e-9)) break;
    const double step = d / slope;
    if (!(std::abs(step) <= kMaxNewtonStep)) break;
    const double z_new = z - step;
    const double d_new = at(z_new);
    if (!(std::abs(d_new) < std::abs(d))) break;
    z = z_new;
    d = d_new;
  }
  if (!(std::abs(d) < kHitEps) || !(z <= z_max)) return false;

  hit->z = z;
  hit->point = add(o, scale(dir, z));
  hit->normal = scene.normal(hit->point);
  const double c = std::min(1.0, std::abs(dot(hit->normal, dir)) / len);
  hit->theta = std::acos(c);
  return true;
}

// The world-frame direction through pixel (u, v), scaled so that its camera z is 1.
Vec3 pixel_direction(const proto::Intrinsics& K, const Mat3& R, double u, double v) {
  return mul(R, Vec3{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0});
}

void check_intrinsics(const proto::Intrinsics& K, const char* what) {
  if (K.width == 0 || K.height == 0) {
    throw std::invalid_argument(std::string(what) + ": intrinsics width and height must be > 0");
  }
  if (!(K.fx > 0) || !(K.fy > 0) || !std::isfinite(K.fx) || !std::isfinite(K.fy) ||
      !std::isfinite(K.cx) || !std::isfinite(K.cy)) {
    throw std::invalid_argument(std::string(what) +
                                ": intrinsics fx, fy must be positive and cx, cy finite");
  }
}

void check_pose(const proto::Pose& p, const char* what) {
  for (double x : p) {
    if (!std::isfinite(x)) throw std::invalid_argument(std::string(what) + ": pose not finite");
  }
}

// Axial sigma of Nguyen et al. 2012 (metres) at depth z and incidence theta (radians).
double axial_sigma(double z, double theta) {
  double s = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
  if (theta > kPi / 3) {
    const double g = kPi / 2 - theta;
    s += 0.0001 / std::sqrt(z) * theta * theta / (g * g);
  }
  return s;
}

// Lateral sigma of Nguyen et al. 2012 (pixels) at incidence theta (radians).
double lateral_sigma(double theta) {
  const double t = std::min(theta, kMaxLateralTheta);
  return 0.8 + 0.035 * t / (kPi / 2 - t);
}

// z rounded to the nearest Kinect v1 disparity step; 0 where it has no valid step.
double quantize_disparity(double z) {
  if (!(z > 0)) return 0;
  const double raw = std::round((1.0 / z - kDisparityB) / kDisparityA);
  const double inv = kDisparityA * raw + kDisparityB;
  return inv > 0 ? 1.0 / inv : 0.0;
}

// Runs fn(row) for every row on up to kMaxThreads threads; rethrows the first failure.
template <typename Fn>
void parallel_rows(std::uint32_t rows, const Fn& fn) {
  const unsigned hw = std::max(1u, std::min(std::thread::hardware_concurrency(), kMaxThreads));
  const unsigned threads = std::min<unsigned>(hw, rows);
  std::vector<std::exception_ptr> errors(threads);
  auto work = [&](unsigned t) {
    try {
      for (std::uint32_t r = t; r < rows; r += threads) fn(r);
    } catch (...) {
      errors[t] = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  unsigned started = 1;
  for (unsigned t = 1; t < threads; ++t) {
    try {
      pool.emplace_back(work, t);
      ++started;
    } catch (const std::system_error&) {
      break;
    }
  }
  // Rows the threads that failed to start would have done.
  for (unsigned t = started; t < threads; ++t) work(t);
  work(0);
  for (std::thread& th : pool) th.join();
  for (const std::exception_ptr& e : errors) {
    if (e) std::rethrow_exception(e);
  }
}

// Depth in metres (0 = none) and colour per pixel: what render() and render_depth_m() share.
void render_pixels(const Scene& scene, const proto::Intrinsics& K, const proto::Pose& pose,
                   const RenderOptions& options, std::vector<double>* depth,
                   std::vector<Rgb>* color) {
  check_intrinsics(K, "render");
  check_pose(pose, "render");
  if (!(options.depth_scale > 0) || !std::isfinite(options.depth_scale)) {
    throw std::invalid_argument("render: depth_scale must be positive");
  }
  if (!(options.min_depth >= 0) || !(options.max_depth > options.min_depth) ||
      !std::isfinite(options.max_depth)) {
    throw std::invalid_argument("render: need 0 <= min_depth < max_depth, finite");
  }
  if (options.max_steps < 1) throw std::invalid_argument("render: max_steps must be >= 1");

  const std::size_t w = K.width, n = w * K.height;
  const Mat3 R = rotation(pose);
  const Vec3 o = translation(pose);
  // Noise and disparity steps can bring surfaces from beyond max_depth into range.
  const double z_max = options.max_depth * 1.25 + 0.1;
  const double max_theta = options.max_incidence_deg * kPi / 180.0;

  // Three draws per pixel in row-major order, drawn up front so rows can run in parallel.
  std::vector<double> draws;
  if (options.noise) {
    draws.resize(3 * n);
    std::mt19937_64 rng(options.seed);
    std::normal_distribution<double> normal(0.0, 1.0);
    for (double& x : draws) x = normal(rng);
  }

  depth->assign(n, 0.0);
  if (color) color->assign(n, Rgb{0, 0, 0});
  parallel_rows(K.height, [&](std::uint32_t v) {
    for (std::size_t u = 0; u < w; ++u) {
      const std::size_t i = v * w + u;
      Hit hit;
      bool ok = trace(scene, o, pixel_direction(K, R, double(u), double(v)), z_max,
                      options.max_steps, &hit);
      double z = hit.z;
      if (options.noise) {
        const double sigma_l = lateral_sigma(ok ? hit.theta : 0.0);
        const double du = sigma_l * draws[3 * i], dv = sigma_l * draws[3 * i + 1];
        ok = trace(scene, o, pixel_direction(K, R, u + du, v + dv), z_max, options.max_steps, &hit);
        if (ok && hit.theta > max_theta) ok = false;
        if (ok) z = hit.z + axial_sigma(hit.z, hit.theta) * draws[3 * i + 2];
      }
      if (!ok) continue;
      if (options.quantize_disparity) z = quantize_disparity(z);
      if (!(z >= options.min_depth && z <= options.max_depth)) continue;
      (*depth)[i] = z;
      if (color) (*color)[i] = scene.color(hit.point);
    }
  });
}

}  // namespace

// --- patterns and primitives -----------------------------------------------------------------

Rgb Pattern::at(const Vec3& p) const {
  switch (kind) {
    case Kind::kSolid:
      return a;
    case Kind::kChecker: {
      // Cells centred on multiples of the period, so surfaces there sit mid-cell.
      long long sum = 0;
      for (double x : p) sum += static_cast<long long>(std::floor(x / period + 0.5));
      return (sum & 1) ? b : a;
    }
    case Kind::kStripes:
      break;
  }
  const Vec3 dir = normalized(direction);
  const double s = 0.5 + 0.5 * std::sin(2 * kPi * dot(p, dir) / period);
  return {channel(a[0] + (b[0] - a[0]) * s), channel(a[1] + (b[1] - a[1]) * s),
          channel(a[2] + (b[2] - a[2]) * s)};
}

Vec3 Sdf::normal(const Vec3& p) const {
  Vec3 g;
  for (int k = 0; k < 3; ++k) {
    Vec3 lo = p, hi = p;
    lo[k] -= kGradientStep;
    hi[k] += kGradientStep;
    g[k] = (distance(hi) - distance(lo)) / (2 * kGradientStep);
  }
  return normalized(g);
}

PlaneSdf::PlaneSdf(const Vec3& point, const Vec3& normal, const Pattern& pattern)
    : Sdf(pattern), point_(point), n_(unit_or_throw(normal, "PlaneSdf normal")) {
  check_finite(point, "PlaneSdf point");
}

double PlaneSdf::distance(const Vec3& p) const {
  return dot(sub(p, point_), n_);
}

SphereSdf::SphereSdf(const Vec3& center, double radius, const Pattern& pattern)
    : Sdf(pattern), c_(center), r_(radius) {
  check_finite(center, "SphereSdf center");
  check_positive(radius, "SphereSdf radius");
}

double SphereSdf::distance(const Vec3& p) const {
  return norm(sub(p, c_)) - r_;
}

Vec3 SphereSdf::normal(const Vec3& p) const {
  const Vec3 n = normalized(sub(p, c_));
  return norm(n) > 0 ? n : Vec3{0, 0, 1};
}

BoxSdf::BoxSdf(const Vec3& center, const Vec3& half, const Mat3& rotation, const Pattern& pattern)
    : Sdf(pattern), c_(center), h_(half), r_(rotation) {
  check_finite(center, "BoxSdf center");
  for (double x : half) check_positive(x, "BoxSdf half extents");
  for (double x : rotation) {
    if (!std::isfinite(x)) throw std::invalid_argument("BoxSdf rotation: must be finite");
  }
}

double BoxSdf::distance(const Vec3& p) const {
  const Vec3 local = mul_transposed(r_, sub(p, c_));
  Vec3 q, outside;
  for (int k = 0; k < 3; ++k) {
    q[k] = std::abs(local[k]) - h_[k];
    outside[k] = std::max(q[k], 0.0);
  }
  return norm(outside) + std::min(std::max({q[0], q[1], q[2]}), 0.0);
}

TorusSdf::TorusSdf(const Vec3& center, const Vec3& axis, double major, double minor,
                   const Pattern& pattern)
    : Sdf(pattern),
      c_(center),
      axis_(unit_or_throw(axis, "TorusSdf axis")),
      major_(major),
      minor_(minor) {
  check_finite(center, "TorusSdf center");
  check_positive(major, "TorusSdf major radius");
  check_positive(minor, "TorusSdf minor radius");
}

double TorusSdf::distance(const Vec3& p) const {
  const Vec3 q = sub(p, c_);
  const double height = dot(q, axis_);
  const double radial = norm(sub(q, scale(axis_, height)));
  return std::hypot(radial - major_, height) - minor_;
}

Vec3 TorusSdf::normal(const Vec3& p) const {
  const Vec3 q = sub(p, c_);
  const double height = dot(q, axis_);
  Vec3 radial = normalized(sub(q, scale(axis_, height)));
  if (!(norm(radial) > 0)) {  // on the axis: every direction is as near; pick one
    radial = normalized(cross(axis_, std::abs(axis_[0]) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0}));
  }
  const Vec3 n = normalized(sub(q, scale(radial, major_)));  // from the core circle
  return norm(n) > 0 ? n : axis_;
}

// --- MeshSdf ---------------------------------------------------------------------------------

MeshSdf::MeshSdf(const mesh::Arrays& closed_mesh, const Pattern& pattern)
    : Sdf(pattern), index_(closed_mesh) {
  // index_ has validated the faces. Weld vertices by exact position.
  std::map<mesh::Vec3f, std::uint32_t> ids;
  std::vector<std::uint32_t> weld(closed_mesh.positions.size());
  for (std::size_t i = 0; i < weld.size(); ++i) {
    weld[i] =
        ids.emplace(closed_mesh.positions[i], static_cast<std::uint32_t>(ids.size())).first->second;
  }
  auto corner = [&](std::uint32_t v) {
    const mesh::Vec3f& p = closed_mesh.positions[v];
    return Vec3{p[0], p[1], p[2]};
  };

  std::vector<Vec3> vertex_sum(ids.size(), Vec3{0, 0, 0});
  std::map<std::pair<std::uint32_t, std::uint32_t>, Vec3> edge_sum;
  auto edge_key = [&](std::uint32_t a, std::uint32_t b) {
    return std::make_pair(std::min(weld[a], weld[b]), std::max(weld[a], weld[b]));
  };
  faces_.resize(closed_mesh.faces.size());
  double volume6 = 0;
  for (std::size_t f = 0; f < faces_.size(); ++f) {
    const mesh::Triangle& t = closed_mesh.faces[f];
    Face& face = faces_[f];
    for (int k = 0; k < 3; ++k) face.corner[k] = corner(t[k]);
    const Vec3& a = face.corner[0];
    const Vec3& b = face.corner[1];
    const Vec3& c = face.corner[2];
    volume6 += dot(a, cross(b, c));
    const Vec3 area2 = cross(sub(b, a), sub(c, a));
    const double longest2 =
        std::max({dot(sub(b, a), sub(b, a)), dot(sub(c, a), sub(c, a)), dot(sub(c, b), sub(c, b))});
    face.normal = norm(area2) > 1e-12 * longest2 ? normalized(area2) : Vec3{0, 0, 0};
    for (int k = 0; k < 3; ++k) {
      const Vec3 e1 = sub(face.corner[(k + 1) % 3], face.corner[k]);
      const Vec3 e2 = sub(face.corner[(k + 2) % 3], face.corner[k]);
      const double angle = std::atan2(norm(cross(e1, e2)), dot(e1, e2));
      Vec3& vs = vertex_sum[weld[t[k]]];
      vs = add(vs, scale(face.normal, angle));
      Vec3& es = edge_sum.emplace(edge_key(t[k], t[(k + 1) % 3]), Vec3{0, 0, 0}).first->second;
      es = add(es, face.normal);
    }
  }
  // Closed and consistently oriented: every edge is used as often in one direction as in the
  // other (faces with a repeated welded vertex use theirs both ways and are left out).
  std::map<std::pair<std::uint32_t, std::uint32_t>, long> balance;
  for (const mesh::Triangle& t : closed_mesh.faces) {
    const std::uint32_t a = weld[t[0]], b = weld[t[1]], c = weld[t[2]];
    if (a == b || b == c || a == c) continue;
    for (const auto& [from, to] : {std::pair{a, b}, std::pair{b, c}, std::pair{c, a}}) {
      balance[{std::min(from, to), std::max(from, to)}] += from < to ? 1 : -1;
    }
  }
  for (const auto& [edge, count] : balance) {
    if (count != 0) {
      throw std::invalid_argument(
          "MeshSdf: the mesh is not closed or not consistently oriented (edge between welded "
          "vertices " +
          std::to_string(edge.first) + " and " + std::to_string(edge.second) + ")");
    }
  }
  // Which side is inside follows from the sign of the enclosed volume.
  double extent = 0;
  for (const Face& face : faces_) {
    for (const Vec3& p : face.corner)
      extent = std::max({extent, std::abs(p[0]), std::abs(p[1]), std::abs(p[2])});
  }
  if (!(std::abs(volume6) > 1e-12 * extent * extent * extent)) {
    throw std::invalid_argument(
        "MeshSdf: the mesh encloses no volume (not closed, or inconsistently oriented)");
  }
  const double flip = volume6 > 0 ? 1.0 : -1.0;
  for (std::size_t f = 0; f < faces_.size(); ++f) {
    const mesh::Triangle& t = closed_mesh.faces[f];
    Face& face = faces_[f];
    face.normal = scale(face.normal, flip);
    for (int k = 0; k < 3; ++k) {
      face.vertex_normal[k] = scale(normalized(vertex_sum[weld[t[k]]]), flip);
      face.edge_normal[k] = scale(normalized(edge_sum[edge_key(t[k], t[(k + 1) % 3])]), flip);
    }
  }

  if (closed_mesh.has_colors() && closed_mesh.colors.size() == closed_mesh.positions.size()) {
    colors_.resize(faces_.size());
    for (std::size_t f = 0; f < faces_.size(); ++f) {
      for (int k = 0; k < 3; ++k) {
        const mesh::Vec3f& c = closed_mesh.colors[closed_mesh.faces[f][k]];
        colors_[f][k] = {channel(255.0 * c[0]), channel(255.0 * c[1]), channel(255.0 * c[2])};
      }
    }
  }
}

double MeshSdf::query(const Vec3& p, std::uint32_t* face_index, Vec3* bary) const {
  const mesh::TriangleIndex::Hit hit = index_.nearest(p);
  const Face& f = faces_[hit.face];
  const Vec3 q = hit.point;
  const Vec3& a = f.corner[0];
  const Vec3& b = f.corner[1];
  const Vec3& c = f.corner[2];
  *face_index = hit.face;

  // Barycentric coordinates of q (least squares; nearest corner on a degenerate face).
  const Vec3 v0 = sub(b, a), v1 = sub(c, a), v2 = sub(q, a);
  const double d00 = dot(v0, v0), d01 = dot(v0, v1), d11 = dot(v1, v1);
  const double d20 = dot(v2, v0), d21 = dot(v2, v1);
  const double den = d00 * d11 - d01 * d01;
  const double longest = std::sqrt(std::max({d00, d11, dot(sub(c, b), sub(c, b))}));
  if (den > 1e-24 * longest * longest * longest * longest) {
    const double l1 = (d11 * d20 - d01 * d21) / den, l2 = (d00 * d21 - d01 * d20) / den;
    *bary = {1 - l1 - l2, l1, l2};
  } else {
    int k = 0;
    for (int j = 1; j < 3; ++j) {
      if (norm(sub(q, f.corner[j])) < norm(sub(q, f.corner[k]))) k = j;
    }
    *bary = {0, 0, 0};
    (*bary)[k] = 1;
  }

  // The feature q lies on: a corner, an edge or the face's interior.
  const double tol = 1e-9 * longest;
  Vec3 pseudo = f.normal;
  double best_corner = kInf, best_edge = kInf;
  for (int k = 0; k < 3; ++k) {
    const double dc = norm(sub(q, f.corner[k]));
    if (dc < best_corner) {
      best_corner = dc;
      if (dc <= tol) pseudo = f.vertex_normal[k];
    }
  }
  if (best_corner > tol) {
    for (int k = 0; k < 3; ++k) {
      const double de = segment_distance(q, f.corner[k], f.corner[(k + 1) % 3]);
      if (de < best_edge) {
        best_edge = de;
        if (de <= tol) pseudo = f.edge_normal[k];
      }
    }
  }
  return dot(sub(p, q), pseudo) < 0 ? -hit.distance : hit.distance;
}

double MeshSdf::distance(const Vec3& p) const {
  std::uint32_t face;
  Vec3 bary;
  return query(p, &face, &bary);
}

Rgb MeshSdf::color(const Vec3& p) const {
  if (colors_.empty()) return Sdf::color(p);
  std::uint32_t face;
  Vec3 bary;
  query(p, &face, &bary);
  Rgb out;
  for (int ch = 0; ch < 3; ++ch) {
    double v = 0;
    for (int k = 0; k < 3; ++k) v += bary[k] * colors_[face][k][ch];
    out[ch] = channel(v);
  }
  return out;
}

// --- Scene -----------------------------------------------------------------------------------

Scene& Scene::add(std::shared_ptr<const Sdf> sdf) {
  if (!sdf) throw std::invalid_argument("Scene::add: null primitive");
  sdfs_.push_back(std::move(sdf));
  return *this;
}

const Sdf* Scene::nearest(const Vec3& p, double* d) const {
  const Sdf* best = nullptr;
  *d = kInf;
  for (const auto& s : sdfs_) {
    const double di = s->distance(p);
    if (best == nullptr || di < *d) {
      *d = di;
      best = s.get();
    }
  }
  return best;
}

double Scene::distance(const Vec3& p) const {
  double d;
  nearest(p, &d);
  return d;
}

Vec3 Scene::normal(const Vec3& p) const {
  double d;
  const Sdf* s = nearest(p, &d);
  return s ? s->normal(p) : Vec3{0, 0, 0};
}

Rgb Scene::color(const Vec3& p) const {
  double d;
  const Sdf* s = nearest(p, &d);
  return s ? s->color(p) : Rgb{0, 0, 0};
}

// --- builders --------------------------------------------------------------------------------

Scene room() {
  using Kind = Pattern::Kind;
  Scene s;
  s.add(std::make_shared<PlaneSdf>(
      Vec3{0, 0, 0}, Vec3{0, 0, 1},
      Pattern{Kind::kStripes, {190, 175, 150}, {110, 95, 80}, 0.2, {1, 2, 0}}));
  s.add(std::make_shared<PlaneSdf>(
      Vec3{0, 0, 0}, Vec3{1, 0, 0},
      Pattern{Kind::kStripes, {80, 110, 200}, {170, 190, 235}, 0.25, {0, 1, 2}}));
  s.add(std::make_shared<PlaneSdf>(
      Vec3{0, 0, 0}, Vec3{0, 1, 0},
      Pattern{Kind::kStripes, {90, 180, 100}, {200, 230, 170}, 0.25, {2, 0, 1}}));
  s.add(std::make_shared<BoxSdf>(
      Vec3{0.4, 0.2, 0.1}, Vec3{0.1, 0.08, 0.1}, axis_angle({0, 0, 1}, 25.0 * kPi / 180.0),
      Pattern{Kind::kChecker, {230, 120, 40}, {90, 50, 160}, 0.05, {1, 1, 1}}));
  s.add(std::make_shared<SphereSdf>(
      Vec3{0.2, 0.45, 0.1}, 0.1,
      Pattern{Kind::kStripes, {220, 60, 60}, {240, 220, 80}, 0.05, {0, 0, 1}}));
  return s;
}

proto::Pose room_camera() {
  return look_at({0.9, 0.9, 0.7}, {0.2, 0.2, 0.15});
}

Scene sphere_scene(const Vec3& center, double radius) {
  Scene s;
  s.add(std::make_shared<SphereSdf>(
      center, radius,
      Pattern{Pattern::Kind::kStripes, {220, 60, 60}, {240, 220, 80}, radius / 2, {1, 2, 3}}));
  return s;
}

Scene plane_scene(const Vec3& point, const Vec3& normal) {
  Scene s;
  s.add(std::make_shared<PlaneSdf>(
      point, normal,
      Pattern{Pattern::Kind::kStripes, {190, 175, 150}, {60, 90, 140}, 0.1, {1, 2, 3}}));
  return s;
}

mesh::Arrays box_mesh(const Vec3& center, const Vec3& half) {
  mesh::Arrays m;
  for (int i = 0; i < 8; ++i) {
    mesh::Vec3f p;
    for (int k = 0; k < 3; ++k) {
      p[k] = static_cast<float>(center[k] + (((i >> k) & 1) ? half[k] : -half[k]));
    }
    m.positions.push_back(p);
  }
  // Face normal +-e_k, spanned by e_u, e_v with e_u x e_v = e_k; corner index bit j = sign on j.
  for (int k = 0; k < 3; ++k) {
    const int u = (k + 1) % 3, v = (k + 2) % 3;
    for (int side = 0; side < 2; ++side) {
      auto idx = [&](int su, int sv) {
        return static_cast<std::uint32_t>((side << k) | (su << u) | (sv << v));
      };
      std::array<std::uint32_t, 4> q{idx(0, 0), idx(1, 0), idx(1, 1), idx(0, 1)};
      if (side == 0) std::swap(q[1], q[3]);  // -e_k: the other way round
      m.faces.push_back({q[0], q[1], q[2]});
      m.faces.push_back({q[0], q[2], q[3]});
    }
  }
  return m;
}

// --- rendering -------------------------------------------------------------------------------

proto::Frame render(const Scene& scene, const proto::Intrinsics& K,
                    const proto::Pose& T_world_camera, const RenderOptions& options) {
  std::vector<double> z;
  std::vector<Rgb> rgb;
  render_pixels(scene, K, T_world_camera, options, &z, &rgb);
  proto::Frame frame;
  frame.intrinsics = K;
  frame.depth_scale = options.depth_scale;
  frame.depth.assign(z.size(), 0);
  frame.color.assign(3 * z.size(), 0);
  for (std::size_t i = 0; i < z.size(); ++i) {
    if (!(z[i] > 0)) continue;
    const double raw = std::round(z[i] * static_cast<double>(options.depth_scale));
    if (!(raw >= 1 && raw <= 65535)) continue;
    frame.depth[i] = static_cast<std::uint16_t>(raw);
    for (int ch = 0; ch < 3; ++ch) frame.color[3 * i + ch] = rgb[i][ch];
  }
  frame.timestamp = 0;
  frame.T_world_camera = T_world_camera;
  return frame;
}

std::vector<float> render_depth_m(const Scene& scene, const proto::Intrinsics& K,
                                  const proto::Pose& T_world_camera, const RenderOptions& options) {
  std::vector<double> z;
  render_pixels(scene, K, T_world_camera, options, &z, nullptr);
  return std::vector<float>(z.begin(), z.end());
}

double true_depth(const Scene& scene, const proto::Intrinsics& K, const proto::Pose& T_world_camera,
                  double u, double v) {
  check_intrinsics(K, "true_depth");
  check_pose(T_world_camera, "true_depth");
  Hit hit;
  const Vec3 dir = pixel_direction(K, rotation(T_world_camera), u, v);
  if (!trace(scene, translation(T_world_camera), dir, kTrueDepthMax, kTrueDepthSteps, &hit)) {
    return 0;
  }
  return hit.z;
}

std::vector<proto::Frame> render_sequence(const Scene& scene, const proto::Intrinsics& K,
                                          const std::vector<proto::Pose>& poses,
                                          const RenderOptions& options) {
  std::vector<proto::Frame> frames;
  frames.reserve(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    RenderOptions o = options;
    o.seed = options.seed + i;
    frames.push_back(render(scene, K, poses[i], o));
    frames.back().timestamp = static_cast<double>(i) / 30.0;
  }
  return frames;
}

// --- trajectories ----------------------------------------------------------------------------

proto::Pose look_at(const Vec3& eye, const Vec3& target, const Vec3& up) {
  check_finite(eye, "look_at eye");
  check_finite(target, "look_at target");
  const Vec3 view = sub(target, eye);
  if (!(norm(view) > 0)) throw std::invalid_argument("look_at: eye and target coincide");
  const Vec3 z = normalized(view);
  Vec3 u = unit_or_throw(up, "look_at up");
  if (norm(cross(z, u)) < 1e-6) {
    int k = 0;
    for (int j = 1; j < 3; ++j) {
      if (std::abs(z[j]) < std::abs(z[k])) k = j;
    }
    u = {0, 0, 0};
    u[k] = 1;
  }
  const Vec3 x = normalized(cross(z, u));
  const Vec3 y = cross(z, x);
  return make_pose({x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]}, eye);
}

std::vector<proto::Pose> orbit(const Vec3& center, double radius, double height, int n,
                               double start_angle, double end_angle) {
  if (n < 1) throw std::invalid_argument("orbit: n must be >= 1");
  std::vector<proto::Pose> poses;
  poses.reserve(n);
  for (int i = 0; i < n; ++i) {
    const double a = n == 1 ? start_angle : start_angle + (end_angle - start_angle) * i / (n - 1);
    const Vec3 eye = add(center, Vec3{radius * std::cos(a), radius * std::sin(a), height});
    poses.push_back(look_at(eye, center));
  }
  return poses;
}

std::vector<proto::Pose> line(const Vec3& from, const Vec3& to, const Vec3& target, int n) {
  if (n < 1) throw std::invalid_argument("line: n must be >= 1");
  std::vector<proto::Pose> poses;
  poses.reserve(n);
  for (int i = 0; i < n; ++i) {
    const double t = n == 1 ? 0.0 : static_cast<double>(i) / (n - 1);
    poses.push_back(look_at(add(from, scale(sub(to, from), t)), target));
  }
  return poses;
}

// --- pose algebra ----------------------------------------------------------------------------

proto::Pose identity_pose() {
  return make_pose(kIdentity3, {0, 0, 0});
}

proto::Pose compose(const proto::Pose& a, const proto::Pose& b) {
  proto::Pose c{};
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += a[4 * i + k] * b[4 * k + j];
      c[4 * i + j] = s;
    }
  }
  return c;
}

proto::Pose inverse(const proto::Pose& p) {
  const Mat3 R = rotation(p);
  const Mat3 Rt{R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]};
  return make_pose(Rt, scale(mul(Rt, translation(p)), -1.0));
}

Vec3 transform(const proto::Pose& p, const Vec3& x) {
  return add(mul(rotation(p), x), translation(p));
}

Mat3 rotation(const proto::Pose& p) {
  return {p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]};
}

Vec3 translation(const proto::Pose& p) {
  return {p[3], p[7], p[11]};
}

proto::Pose make_pose(const Mat3& R, const Vec3& t) {
  return {R[0], R[1], R[2], t[0], R[3], R[4], R[5], t[1], R[6], R[7], R[8], t[2], 0, 0, 0, 1};
}

Mat3 axis_angle(const Vec3& axis, double angle) {
  const Vec3 k = unit_or_throw(axis, "axis_angle axis");
  const double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  return {t * k[0] * k[0] + c,        t * k[0] * k[1] - s * k[2], t * k[0] * k[2] + s * k[1],
          t * k[0] * k[1] + s * k[2], t * k[1] * k[1] + c,        t * k[1] * k[2] - s * k[0],
          t * k[0] * k[2] - s * k[1], t * k[1] * k[2] + s * k[0], t * k[2] * k[2] + c};
}

proto::Pose from_axis_angle(const Vec3& axis, double angle, const Vec3& translation) {
  return make_pose(axis_angle(axis, angle), translation);
}

double rotation_angle_deg(const proto::Pose& a, const proto::Pose& b) {
  const Mat3 Ra = rotation(a), Rb = rotation(b);
  Mat3 r{};  // Ra^T Rb
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      for (int k = 0; k < 3; ++k) r[3 * i + j] += Ra[3 * k + i] * Rb[3 * k + j];
    }
  }
  // 2 sin theta = |axis part|, 2 cos theta = trace - 1: atan2 stays accurate near 0 and 180.
  const Vec3 w{r[7] - r[5], r[2] - r[6], r[3] - r[1]};
  return std::atan2(norm(w), r[0] + r[4] + r[8] - 1) * 180.0 / kPi;
}

double translation_distance(const proto::Pose& a, const proto::Pose& b) {
  return norm(sub(translation(a), translation(b)));
}

Vec3 project(const proto::Intrinsics& K, const proto::Pose& T_world_camera, const Vec3& x) {
  const Vec3 c = mul_transposed(rotation(T_world_camera), sub(x, translation(T_world_camera)));
  return {K.fx * c[0] / c[2] + K.cx, K.fy * c[1] / c[2] + K.cy, c[2]};
}

}  // namespace fusion::test
