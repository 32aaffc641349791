#include "mesh/metrics.hpp"

#include "mesh/parallel.hpp"

#include "mesh/vec3.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <utility>

namespace fusion::mesh {
namespace {

using namespace vec;

// Degenerate: twice the area at most this times the longest edge squared (see metrics.hpp).
constexpr double kDegenerateRatio = 1e-12;
// The index measures triangles at least this flat as their edges: the Voronoi-region formulas
// cancel catastrophically on slivers and divide by zero on degenerate triangles.
constexpr double kSliverRatio = 1e-6;
constexpr std::uint32_t kLeafSize = 4;
constexpr int kSahBins = 16;
// From this depth on nodes split at the median, which bounds the depth by kMaxSahDepth + 32 and
// so the traversal stack, which holds at most depth + 1 entries.
constexpr int kMaxSahDepth = 48;
constexpr int kStackSize = 128;
// Queries are summed per chunk of this many points, then the chunks in order: the result does not
// depend on the number of threads.
constexpr std::size_t kChunk = 1024;
constexpr unsigned kMaxThreads = 8;
// See AngleStats::min_angle_histogram.
constexpr double kBinEdgeSlackDeg = 1e-9;

template <typename T>
bool finite3(const std::array<T, 3>& v) {
  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

// Whether triangle abc is at least `ratio` flat: twice its area <= ratio * longest edge squared.
bool flat(const D3& a, const D3& b, const D3& c, double ratio) {
  D3 ab = sub(b, a), ac = sub(c, a), bc = sub(c, b);
  double longest2 = std::max({dot(ab, ab), dot(ac, ac), dot(bc, bc)});
  return !(norm(cross(ab, ac)) > ratio * longest2);
}

bool repeats_index(const Triangle& f) {
  return f[0] == f[1] || f[1] == f[2] || f[0] == f[2];
}

bool degenerate(const Arrays& m, const Triangle& f) {
  return repeats_index(f) || flat(to_d(m.positions[f[0]]), to_d(m.positions[f[1]]),
                                  to_d(m.positions[f[2]]), kDegenerateRatio);
}

// Throws unless every face's indices are in range and name finite vertices.
void check_faces(const Arrays& m, const std::string& what) {
  const std::size_t n = m.positions.size();
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    for (std::uint32_t v : m.faces[f]) {
      if (v >= n) {
        throw std::invalid_argument(what + ": face " + std::to_string(f) + " has vertex index " +
                                    std::to_string(v) + ", out of range for " + std::to_string(n) +
                                    " vertices");
      }
      if (!finite3(m.positions[v])) {
        throw std::invalid_argument(what + ": face " + std::to_string(f) + " uses vertex " +
                                    std::to_string(v) + ", which has a non-finite coordinate");
      }
    }
  }
}

// Throws unless every point is finite; `what` names the function and the kind of point.
void check_points(const std::vector<Vec3f>& points, const std::string& what) {
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!finite3(points[i])) {
      throw std::invalid_argument(what + " " + std::to_string(i) + " has a non-finite coordinate");
    }
  }
}

void check_colors(const Arrays& m, const std::string& what) {
  if (!m.has_colors()) throw std::invalid_argument(what + ": the mesh has no colours");
  if (m.colors.size() != m.positions.size()) {
    throw std::invalid_argument(what + ": the mesh has " + std::to_string(m.colors.size()) +
                                " colours for " + std::to_string(m.positions.size()) + " vertices");
  }
  for (std::size_t i = 0; i < m.colors.size(); ++i) {
    if (!finite3(m.colors[i])) {
      throw std::invalid_argument(what + ": the colour of vertex " + std::to_string(i) +
                                  " is not finite");
    }
  }
}

// Runs fn(chunk, begin, end) over [0, n) in chunks of kChunk on up to kMaxThreads threads.
template <typename Fn>
void parallel_chunks(std::size_t n, const Fn& fn) {
  parallel::for_chunks(n, kChunk, parallel::hardware_threads(kMaxThreads), fn);
}

D3 closest_on_segment(const D3& p, const D3& a, const D3& b) {
  D3 d = sub(b, a);
  double dd = dot(d, d);
  if (!(dd > 0)) return a;
  double t = dot(sub(p, a), d) / dd;
  if (t <= 0) return a;
  if (t >= 1) return b;
  return add(a, scale(d, t));
}

D3 closest_on_edges(const D3& p, const D3& a, const D3& b, const D3& c) {
  D3 best = closest_on_segment(p, a, b);
  double best2 = dist2(p, best);
  for (const D3& q : {closest_on_segment(p, b, c), closest_on_segment(p, c, a)}) {
    double d2 = dist2(p, q);
    if (d2 < best2) {
      best2 = d2;
      best = q;
    }
  }
  return best;
}

// The closest point of triangle abc to p by its Voronoi regions (Ericson, Real-Time Collision
// Detection, 5.1.5). Vertex regions return the vertex itself, so a query at a vertex is exact.
D3 closest_on_triangle(const D3& p, const D3& a, const D3& b, const D3& c) {
  const D3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const D3 bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return add(a, scale(ab, d1 / (d1 - d3)));
  const D3 cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return add(a, scale(ac, d2 / (d2 - d6)));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
    return add(b, scale(sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6))));
  }
  const double sum = va + vb + vc;
  const double v = vb / sum, w = vc / sum;
  // Only rounding on a near-sliver can get here with inconsistent signs.
  if (!(sum > 0) || !(v >= 0) || !(w >= 0) || !(v + w <= 1)) return closest_on_edges(p, a, b, c);
  return add(a, add(scale(ab, v), scale(ac, w)));
}

// Squared distance from p to the box [lo, hi] (0 inside).
double box_dist2(const std::array<float, 3>& lo, const std::array<float, 3>& hi, const D3& p) {
  double d2 = 0;
  for (int k = 0; k < 3; ++k) {
    const double below = lo[k] - p[k], above = p[k] - hi[k];
    const double d = below > 0 ? below : (above > 0 ? above : 0.0);
    d2 += d * d;
  }
  return d2;
}

std::array<float, 3> to_f(const D3& v) {
  return {static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2])};
}

struct Box {
  D3 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
        std::numeric_limits<double>::infinity()};
  D3 hi{-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
        -std::numeric_limits<double>::infinity()};

  void grow(const D3& p) {
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
  }
  void grow(const Box& b) {  // an empty b changes nothing
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], b.lo[k]);
      hi[k] = std::max(hi[k], b.hi[k]);
    }
  }
  // Half the surface area; 0 for an empty box.
  double half_area() const {
    if (lo[0] > hi[0]) return 0;
    D3 e = sub(hi, lo);
    return e[0] * e[1] + e[1] * e[2] + e[2] * e[0];
  }
};

}  // namespace

TriangleIndex::TriangleIndex(const Arrays& mesh) {
  if (mesh.faces.empty()) throw std::invalid_argument("TriangleIndex: the mesh has no faces");
  check_faces(mesh, "TriangleIndex");
  if (mesh.faces.size() > std::numeric_limits<std::uint32_t>::max() / 2) {
    throw std::invalid_argument("TriangleIndex: too many faces (" +
                                std::to_string(mesh.faces.size()) + ")");
  }
  const auto n = static_cast<std::uint32_t>(mesh.faces.size());

  std::vector<Box> boxes(n);
  std::vector<D3> centers(n);
  for (std::uint32_t f = 0; f < n; ++f) {
    for (std::uint32_t v : mesh.faces[f]) boxes[f].grow(to_d(mesh.positions[v]));
    centers[f] = scale(add(boxes[f].lo, boxes[f].hi), 0.5);
  }
  std::vector<std::uint32_t> order(n);
  for (std::uint32_t f = 0; f < n; ++f) order[f] = f;

  struct Task {
    std::uint32_t node, begin, end;
    int depth;
  };
  // The root, then an unused slot, so that every pair of siblings starts at an even index.
  nodes_.reserve(2 * (n / kLeafSize + 2));
  nodes_.resize(2);
  std::vector<Task> tasks{{0, 0, n, 0}};
  while (!tasks.empty()) {
    const Task t = tasks.back();
    tasks.pop_back();
    Box bounds, cbounds;
    for (std::uint32_t i = t.begin; i < t.end; ++i) {
      bounds.grow(boxes[order[i]]);
      cbounds.grow(centers[order[i]]);
    }
    nodes_[t.node].lo = to_f(bounds.lo);  // exact: minima and maxima of floats
    nodes_[t.node].hi = to_f(bounds.hi);
    const std::uint32_t count = t.end - t.begin;
    if (count <= kLeafSize) {
      nodes_[t.node].first = t.begin;
      nodes_[t.node].count = count;
      continue;
    }

    const D3 extent = sub(cbounds.hi, cbounds.lo);
    const int axis = extent[0] >= extent[1] ? (extent[0] >= extent[2] ? 0 : 2)
                                            : (extent[1] >= extent[2] ? 1 : 2);
    std::uint32_t mid = t.begin + count / 2;
    if (!(extent[axis] > 0)) {
      // All centres coincide: any halving will do.
    } else if (t.depth >= kMaxSahDepth) {
      std::nth_element(
          order.begin() + t.begin, order.begin() + mid, order.begin() + t.end,
          [&](std::uint32_t x, std::uint32_t y) { return centers[x][axis] < centers[y][axis]; });
    } else {
      // Binned SAH: cost of a split = sum over both sides of half area * triangle count.
      const double lo = cbounds.lo[axis], width = extent[axis];
      auto bin_of = [&](std::uint32_t f) {
        return std::min(kSahBins - 1, static_cast<int>((centers[f][axis] - lo) / width * kSahBins));
      };
      std::array<Box, kSahBins> bin_box;
      std::array<std::uint32_t, kSahBins> bin_count{};
      for (std::uint32_t i = t.begin; i < t.end; ++i) {
        int b = bin_of(order[i]);
        bin_box[b].grow(boxes[order[i]]);
        ++bin_count[b];
      }
      std::array<double, kSahBins> right_cost{};
      Box acc;
      std::uint32_t acc_count = 0;
      for (int b = kSahBins - 1; b > 0; --b) {
        acc.grow(bin_box[b]);
        acc_count += bin_count[b];
        right_cost[b] = acc.half_area() * acc_count;
      }
      acc = Box{};
      acc_count = 0;
      int best_split = -1;  // left side: bins [0, best_split]
      double best_cost = std::numeric_limits<double>::infinity();
      for (int b = 0; b + 1 < kSahBins; ++b) {
        acc.grow(bin_box[b]);
        acc_count += bin_count[b];
        if (acc_count == 0 || acc_count == count) continue;
        double cost = acc.half_area() * acc_count + right_cost[b + 1];
        if (cost < best_cost) {
          best_cost = cost;
          best_split = b;
        }
      }
      if (best_split >= 0) {
        auto it = std::partition(order.begin() + t.begin, order.begin() + t.end,
                                 [&](std::uint32_t f) { return bin_of(f) <= best_split; });
        mid = static_cast<std::uint32_t>(it - order.begin());
      }
      if (mid == t.begin || mid == t.end) {
        mid = t.begin + count / 2;
        std::nth_element(
            order.begin() + t.begin, order.begin() + mid, order.begin() + t.end,
            [&](std::uint32_t x, std::uint32_t y) { return centers[x][axis] < centers[y][axis]; });
      }
    }

    const auto left = static_cast<std::uint32_t>(nodes_.size());
    nodes_[t.node].first = left;
    nodes_[t.node].count = 0;
    nodes_.push_back({});
    nodes_.push_back({});
    tasks.push_back({left + 1, mid, t.end, t.depth + 1});
    tasks.push_back({left, t.begin, mid, t.depth + 1});
  }

  tris_.reserve(n);
  for (std::uint32_t f : order) {
    const Triangle& face = mesh.faces[f];
    const Vec3f &a = mesh.positions[face[0]], &b = mesh.positions[face[1]],
                &c = mesh.positions[face[2]];
    tris_.push_back({{a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]},
                     f,
                     flat(to_d(a), to_d(b), to_d(c), kSliverRatio) ? 1u : 0u});
  }
}

TriangleIndex::Hit TriangleIndex::nearest(const std::array<double, 3>& p) const {
  if (!finite3(p)) {
    throw std::invalid_argument(
        "TriangleIndex::nearest: the query point has a non-finite coordinate");
  }
  double best2 = std::numeric_limits<double>::infinity();
  std::uint32_t best_tri = 0;
  D3 best_point{tris_[0].abc[0], tris_[0].abc[1], tris_[0].abc[2]};

  struct Entry {
    std::uint32_t node;
    double d2;
  };
  std::array<Entry, kStackSize> stack;
  int top = 0;
  stack[top++] = {0, box_dist2(nodes_[0].lo, nodes_[0].hi, p)};
  while (top > 0) {
    const Entry e = stack[--top];
    if (e.d2 >= best2) continue;
    const Node& node = nodes_[e.node];
    if (node.count > 0) {
      for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
        const Tri& t = tris_[i];
        const D3 a{t.abc[0], t.abc[1], t.abc[2]}, b{t.abc[3], t.abc[4], t.abc[5]},
            c{t.abc[6], t.abc[7], t.abc[8]};
        const D3 q = t.flat ? closest_on_edges(p, a, b, c) : closest_on_triangle(p, a, b, c);
        double d2 = dist2(p, q);
        if (d2 < best2) {
          best2 = d2;
          best_tri = i;
          best_point = q;
        }
      }
      continue;
    }
    std::uint32_t near = node.first, far = node.first + 1;
    double near2 = box_dist2(nodes_[near].lo, nodes_[near].hi, p);
    double far2 = box_dist2(nodes_[far].lo, nodes_[far].hi, p);
    if (far2 < near2) {
      std::swap(near, far);
      std::swap(near2, far2);
    }
    if (far2 < best2) stack[top++] = {far, far2};
    if (near2 < best2) stack[top++] = {near, near2};
  }
  // best2 stays infinite only when every squared distance overflows (a query near 1e154).
  return {std::sqrt(best2), tris_[best_tri].face, best_point};
}

namespace {

// Distances from points already checked to be finite.
DistanceStats distances(const std::vector<Vec3f>& points, const TriangleIndex& target) {
  struct Part {
    double sum = 0, sum2 = 0, max = 0;
  };
  std::vector<Part> parts((points.size() + kChunk - 1) / kChunk);
  parallel_chunks(points.size(), [&](std::size_t c, std::size_t begin, std::size_t end) {
    Part part;
    for (std::size_t i = begin; i < end; ++i) {
      double d = target.nearest(to_d(points[i])).distance;
      part.sum += d;
      part.sum2 += d * d;
      part.max = std::max(part.max, d);
    }
    parts[c] = part;
  });
  DistanceStats s;
  if (points.empty()) return s;
  double sum = 0, sum2 = 0;
  for (const Part& part : parts) {
    sum += part.sum;
    sum2 += part.sum2;
    s.max = std::max(s.max, part.max);
  }
  s.samples = points.size();
  s.mean = sum / static_cast<double>(s.samples);
  s.rms = std::sqrt(sum2 / static_cast<double>(s.samples));
  return s;
}

// Unnormalised face normal (twice the area long) in double.
D3 face_cross(const Arrays& m, const Triangle& f) {
  const D3 a = to_d(m.positions[f[0]]);
  return cross(sub(to_d(m.positions[f[1]]), a), sub(to_d(m.positions[f[2]]), a));
}

// vertex_normals() of a mesh whose faces were checked.
std::vector<Vec3f> vertex_normals_checked(const Arrays& m) {
  std::vector<D3> sums(m.positions.size(), D3{0, 0, 0});
  for (const Triangle& f : m.faces) {
    if (degenerate(m, f)) continue;
    const D3 n = face_cross(m, f);
    for (std::uint32_t v : f) sums[v] = add(sums[v], n);
  }
  std::vector<Vec3f> normals(m.positions.size(), Vec3f{0, 0, 0});
  for (std::size_t v = 0; v < sums.size(); ++v) {
    double len = norm(sums[v]);
    if (len > 0 && std::isfinite(len)) {
      const D3 u = scale(sums[v], 1 / len);
      normals[v] = {static_cast<float>(u[0]), static_cast<float>(u[1]), static_cast<float>(u[2])};
    }
  }
  return normals;
}

// Unit face normals in double, zero for degenerate faces, of a mesh whose faces were checked.
std::vector<D3> face_normals_checked(const Arrays& m) {
  std::vector<D3> normals(m.faces.size(), D3{0, 0, 0});
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    if (degenerate(m, m.faces[f])) continue;
    const D3 n = face_cross(m, m.faces[f]);
    normals[f] = scale(n, 1 / norm(n));
  }
  return normals;
}

// The nearest-rank percentile (percent in 1..100) of values sorted ascending, not empty.
double nearest_rank(const std::vector<double>& sorted, std::size_t percent) {
  std::size_t rank = (percent * sorted.size() + 99) / 100;  // ceil(percent / 100 * n)
  return sorted[std::max<std::size_t>(rank, 1) - 1];
}

}  // namespace

int intensity_bin(const Vec3f& rgb) {
  const double intensity = (static_cast<double>(rgb[0]) + rgb[1] + rgb[2]) / 3.0;
  return static_cast<int>(std::clamp(std::round(255.0 * intensity), 0.0, 255.0));
}

double SurfaceDistance::hausdorff() const {
  return std::max(a_to_b.max, b_to_a.max);
}

SurfaceDistance surface_distance(const Arrays& a, const Arrays& b) {
  if (a.faces.empty() && b.faces.empty()) {
    throw std::invalid_argument(
        "surface_distance: neither a nor b has faces (two point clouds have no surface to measure "
        "against)");
  }
  check_faces(a, "surface_distance: a");
  check_faces(b, "surface_distance: b");
  check_points(a.positions, "surface_distance: a: vertex");
  check_points(b.positions, "surface_distance: b: vertex");
  SurfaceDistance r;
  if (!b.faces.empty()) r.a_to_b = distances(a.positions, TriangleIndex(b));
  if (!a.faces.empty()) r.b_to_a = distances(b.positions, TriangleIndex(a));
  return r;
}

DistanceStats distance_to_surface(const std::vector<std::array<float, 3>>& points,
                                  const TriangleIndex& target) {
  check_points(points, "distance_to_surface: point");
  return distances(points, target);
}

std::vector<std::array<float, 3>> vertex_normals(const Arrays& m) {
  check_faces(m, "vertex_normals");
  return vertex_normals_checked(m);
}

std::vector<std::array<float, 3>> face_normals(const Arrays& m) {
  check_faces(m, "face_normals");
  std::vector<Vec3f> out;
  out.reserve(m.faces.size());
  for (const D3& n : face_normals_checked(m)) {
    out.push_back({static_cast<float>(n[0]), static_cast<float>(n[1]), static_cast<float>(n[2])});
  }
  return out;
}

namespace {

// Angle of each normal to the face normal of the reference triangle nearest its point; NaN where
// the normal is zero or not finite or the nearest triangle is degenerate.
std::vector<double> angles_to_reference(const std::vector<D3>& points,
                                        const std::vector<D3>& normals, const Arrays& reference,
                                        bool ignore_orientation) {
  const std::vector<D3> reference_normals = face_normals_checked(reference);
  const TriangleIndex index(reference);
  // Each slot is written by one thread only.
  std::vector<double> angles(points.size(), std::numeric_limits<double>::quiet_NaN());
  parallel_chunks(angles.size(), [&](std::size_t, std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const D3& n = normals[i];
      const double len = norm(n);
      if (!(len > 0) || !std::isfinite(len)) continue;
      const D3& r = reference_normals[index.nearest(points[i]).face];
      if (r[0] == 0 && r[1] == 0 && r[2] == 0) continue;
      const double a = angle_deg(n, r);
      angles[i] = ignore_orientation ? std::min(a, 180.0 - a) : a;
    }
  });
  return angles;
}

NormalError summarise_angles(const std::vector<double>& angles) {
  std::vector<double> kept;
  kept.reserve(angles.size());
  for (double a : angles) {
    if (!std::isnan(a)) kept.push_back(a);
  }
  NormalError e;
  if (kept.empty()) return e;
  double sum = 0, sum2 = 0;
  for (double a : kept) {
    sum += a;
    sum2 += a * a;
    e.max_deg = std::max(e.max_deg, a);
  }
  e.samples = kept.size();
  e.mean_deg = sum / static_cast<double>(e.samples);
  e.rms_deg = std::sqrt(sum2 / static_cast<double>(e.samples));
  std::sort(kept.begin(), kept.end());
  e.p95_deg = nearest_rank(kept, 95);
  return e;
}

}  // namespace

NormalError normal_error(const Arrays& mesh, const Arrays& reference, bool ignore_orientation) {
  if (reference.faces.empty()) {
    throw std::invalid_argument("normal_error: the reference has no faces");
  }
  check_faces(reference, "normal_error: reference");
  check_points(mesh.positions, "normal_error: mesh: vertex");
  if (mesh.has_normals() && mesh.normals.size() != mesh.positions.size()) {
    throw std::invalid_argument("normal_error: the mesh has " +
                                std::to_string(mesh.normals.size()) + " normals for " +
                                std::to_string(mesh.positions.size()) + " vertices");
  }
  std::vector<Vec3f> computed;
  if (!mesh.has_normals()) {
    check_faces(mesh, "normal_error: mesh");
    computed = vertex_normals_checked(mesh);
  }
  const std::vector<Vec3f>& normals = mesh.has_normals() ? mesh.normals : computed;
  std::vector<D3> points(mesh.positions.size()), ns(normals.size());
  for (std::size_t i = 0; i < points.size(); ++i) points[i] = to_d(mesh.positions[i]);
  for (std::size_t i = 0; i < ns.size(); ++i) ns[i] = to_d(normals[i]);
  return summarise_angles(angles_to_reference(points, ns, reference, ignore_orientation));
}

NormalError face_normal_error(const Arrays& mesh, const Arrays& reference,
                              bool ignore_orientation) {
  if (reference.faces.empty()) {
    throw std::invalid_argument("face_normal_error: the reference has no faces");
  }
  check_faces(reference, "face_normal_error: reference");
  check_faces(mesh, "face_normal_error: mesh");
  std::vector<D3> centroids(mesh.faces.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const Triangle& t = mesh.faces[f];
    centroids[f] = scale(add(add(to_d(mesh.positions[t[0]]), to_d(mesh.positions[t[1]])),
                             to_d(mesh.positions[t[2]])),
                         1.0 / 3.0);
  }
  return summarise_angles(
      angles_to_reference(centroids, face_normals_checked(mesh), reference, ignore_orientation));
}

AngleStats angle_stats(const Arrays& m) {
  check_faces(m, "angle_stats");
  AngleStats s;
  std::vector<double> mins;
  mins.reserve(m.faces.size());
  double lowest = std::numeric_limits<double>::infinity(), highest = 0, sum = 0;
  for (const Triangle& f : m.faces) {
    if (degenerate(m, f)) {
      ++s.degenerate;
      continue;
    }
    const D3 a = to_d(m.positions[f[0]]), b = to_d(m.positions[f[1]]), c = to_d(m.positions[f[2]]);
    const std::array<double, 3> angles{angle_deg(sub(b, a), sub(c, a)),
                                       angle_deg(sub(a, b), sub(c, b)),
                                       angle_deg(sub(a, c), sub(b, c))};
    const double lo = std::min({angles[0], angles[1], angles[2]});
    const double hi = std::max({angles[0], angles[1], angles[2]});
    lowest = std::min(lowest, lo);
    highest = std::max(highest, hi);
    sum += lo;
    mins.push_back(lo);
    const int bin = static_cast<int>(std::floor((lo + kBinEdgeSlackDeg) / 5.0));
    ++s.min_angle_histogram[std::clamp(bin, 0, 11)];
  }
  s.triangles = mins.size();
  if (mins.empty()) return s;
  s.min_deg = lowest;
  s.max_deg = highest;
  s.mean_min_deg = sum / static_cast<double>(mins.size());
  std::sort(mins.begin(), mins.end());
  s.p5_min_deg = nearest_rank(mins, 5);
  return s;
}

std::array<std::uint64_t, 256> intensity_histogram(const Arrays& m) {
  check_colors(m, "intensity_histogram");
  std::array<std::uint64_t, 256> h{};
  for (const Vec3f& c : m.colors) ++h[intensity_bin(c)];
  return h;
}

std::vector<double> vertex_areas(const Arrays& m) {
  check_faces(m, "vertex_areas");
  std::vector<double> areas(m.positions.size(), 0.0);
  for (const Triangle& f : m.faces) {
    const double third = norm(face_cross(m, f)) / 6.0;  // a third of the area
    for (std::uint32_t v : f) areas[v] += third;
  }
  return areas;
}

std::array<double, 256> intensity_histogram_weighted(const Arrays& m) {
  check_colors(m, "intensity_histogram_weighted");
  check_faces(m, "intensity_histogram_weighted");
  const std::vector<double> areas = vertex_areas(m);
  std::array<double, 256> h{};
  for (std::size_t v = 0; v < areas.size(); ++v) h[intensity_bin(m.colors[v])] += areas[v];
  return h;
}

}  // namespace fusion::mesh
