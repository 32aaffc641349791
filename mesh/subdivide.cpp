#include "mesh/subdivide.hpp"

#include "mesh/parallel.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <type_traits>
#include <utility>

#include "mesh/metrics.hpp"

namespace fusion::mesh {
namespace {

constexpr std::uint32_t kNone = UINT32_MAX;
constexpr double kPi = 3.14159265358979323846;
constexpr unsigned kMaxThreads = 8;
constexpr std::size_t kHardMaxFaces = std::size_t(1) << 31;
// Half-edges are numbered 3f + k in 32 bits, kNone excluded.
constexpr std::size_t kMaxTopologyFaces = (std::size_t(UINT32_MAX) - 1) / 3;

// Appends piecewise (GCC 12 warns falsely on "literal" + std::string).
template <typename T>
void append(std::string& s, const T& part) {
  if constexpr (std::is_integral_v<T>) {
    s += std::to_string(part);
  } else if constexpr (std::is_floating_point_v<T>) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", double(part));
    s += buf;
  } else {
    s += part;
  }
}

// Throws std::invalid_argument with the parts (strings and numbers) concatenated.
template <typename... T>
[[noreturn]] void fail(const T&... parts) {
  std::string msg = "butterfly_subdivide: ";
  (append(msg, parts), ...);
  throw std::invalid_argument(msg);
}

// Runs fn(begin, end) over [0, n) in chunks of `chunk` on up to kMaxThreads threads.
template <typename Fn>
void parallel_for(std::size_t n, std::size_t chunk, const Fn& fn) {
  parallel::for_chunks(n, chunk, parallel::hardware_threads(kMaxThreads),
                       [&](std::size_t, std::size_t begin, std::size_t end) { fn(begin, end); });
}

// Half-edge h = 3f + k runs from corner k of face f to corner k + 1.
inline std::uint32_t next_he(std::uint32_t h) {
  return h % 3 == 2 ? h - 2 : h + 1;
}
inline std::uint32_t prev_he(std::uint32_t h) {
  return h % 3 == 0 ? h + 2 : h - 1;
}
inline std::uint32_t origin_of(const std::vector<Triangle>& faces, std::uint32_t h) {
  return faces[h / 3][h % 3];
}
inline std::uint32_t target_of(const std::vector<Triangle>& faces, std::uint32_t h) {
  return faces[h / 3][(h % 3 + 1) % 3];
}

// The connectivity one level needs. For a boundary vertex `out` is its one outgoing half-edge
// without a twin; for an interior vertex the smallest outgoing half-edge (where its ring starts).
struct Topology {
  std::vector<std::uint32_t> twin;     // per half-edge: the opposite half-edge, kNone on a boundary
  std::vector<std::uint32_t> out;      // per vertex; kNone for vertices no face uses
  std::vector<std::uint32_t> valence;  // per vertex: its number of neighbours
  std::vector<std::uint8_t> boundary;  // per vertex: 1 on a boundary
};

// Builds and validates the topology of a face array whose indices are in range and whose faces
// repeat no vertex: twins by binary search in each vertex's outgoing half-edges (a counting sort
// by origin, then each list sorted by target), then one walk round each vertex's fan.
Topology build_topology(const std::vector<Triangle>& faces, std::size_t vertex_count) {
  const std::size_t H = faces.size() * 3;
  std::vector<std::uint32_t> start(vertex_count + 1, 0);
  for (const Triangle& t : faces)
    for (std::uint32_t v : t) ++start[v + 1];
  for (std::size_t v = 0; v < vertex_count; ++v) start[v + 1] += start[v];
  struct Out {
    std::uint32_t h, to;
  };
  std::vector<Out> outs(H);
  {
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::uint32_t h = 0; h < H; ++h)
      outs[fill[origin_of(faces, h)]++] = {h, target_of(faces, h)};
  }
  // Each vertex's list sorted by target, so that an edge is found by binary search: O(K log K)
  // at a vertex of valence K, not O(K^2).
  auto by_target = [](const Out& x, const Out& y) {
    return x.to != y.to ? x.to < y.to : x.h < y.h;
  };
  parallel_for(vertex_count, std::size_t(1) << 14, [&](std::size_t begin, std::size_t end) {
    for (std::size_t v = begin; v < end; ++v)
      std::sort(outs.begin() + start[v], outs.begin() + start[v + 1], by_target);
  });
  // The half-edges from a to b: a range of a's list.
  auto run = [&](std::uint32_t a, std::uint32_t b) {
    return std::equal_range(outs.begin() + start[a], outs.begin() + start[a + 1], Out{0, b},
                            [](const Out& x, const Out& y) { return x.to < y.to; });
  };

  Topology t;
  t.twin.assign(H, kNone);
  parallel_for(H, std::size_t(1) << 15, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const auto h = static_cast<std::uint32_t>(i);
      const std::uint32_t a = origin_of(faces, h), b = target_of(faces, h);
      const auto same_run = run(a, b), opposite_run = run(b, a);
      const auto same = static_cast<std::size_t>(same_run.second - same_run.first);
      const auto opposite = static_cast<std::size_t>(opposite_run.second - opposite_run.first);
      if (same + opposite > 2) {
        std::vector<std::uint32_t> fs;
        for (auto it = same_run.first; it != same_run.second; ++it) fs.push_back(it->h / 3);
        for (auto it = opposite_run.first; it != opposite_run.second; ++it) fs.push_back(it->h / 3);
        std::sort(fs.begin(), fs.end());
        std::string list;
        for (std::size_t j = 0; j < fs.size() && j < 6; ++j) append(list, " "), append(list, fs[j]);
        if (fs.size() > 6) list += " ...";
        fail("non-manifold edge (", std::min(a, b), ", ", std::max(a, b), "): ", fs.size(),
             " faces share it (faces", list, "); mesh::repair() separates such sheets");
      }
      if (same > 1) {
        const std::uint32_t other =
            same_run.first->h == h ? (same_run.first + 1)->h : same_run.first->h;
        fail("faces ", std::min(h, other) / 3, " and ", std::max(h, other) / 3,
             " both run from vertex ", a, " to vertex ", b,
             ": the mesh is not consistently oriented (mesh::repair() orients it)");
      }
      t.twin[h] = opposite ? opposite_run.first->h : kNone;
    }
  });

  t.out.assign(vertex_count, kNone);
  t.valence.assign(vertex_count, 0);
  t.boundary.assign(vertex_count, 0);
  parallel_for(vertex_count, std::size_t(1) << 15, [&](std::size_t begin, std::size_t end) {
    for (std::size_t v = begin; v < end; ++v) {
      const std::uint32_t degree = start[v + 1] - start[v];
      if (degree == 0) continue;
      std::uint32_t open = kNone, opens = 0, smallest = kNone;
      for (std::uint32_t k = start[v]; k < start[v + 1]; ++k) {
        smallest = std::min(smallest, outs[k].h);
        if (t.twin[outs[k].h] == kNone && opens++ == 0) open = outs[k].h;
      }
      const std::uint32_t first = opens ? open : smallest;
      std::uint32_t steps = 1;
      for (std::uint32_t g = first; steps <= degree; ++steps) {
        const std::uint32_t r = t.twin[prev_he(g)];
        if (r == kNone || r == first) break;
        g = r;
      }
      if (opens > 1 || steps != degree) {
        fail("non-manifold vertex ", v,
             ": its faces form more than one fan (mesh::repair() splits it)");
      }
      if (!opens && degree < 3) {
        fail("vertex ", v,
             " is interior with only 2 faces around it (two faces with the same corners, wound"
             " oppositely)");
      }
      t.out[v] = first;
      t.boundary[v] = opens ? 1 : 0;
      t.valence[v] = degree + t.boundary[v];
    }
  });
  return t;
}

// The topology of the level that Level::run() makes from one with topology `t` and faces
// `face_count`, derived without a search (see the output layout in the header).
Topology derive_topology(const Topology& t, std::size_t face_count,
                         const std::vector<std::uint32_t>& edge_of, std::size_t edge_count) {
  const std::size_t V = t.out.size();
  Topology n;
  n.twin.resize(face_count * 12);
  parallel_for(face_count, std::size_t(1) << 14, [&](std::size_t begin, std::size_t end) {
    for (std::size_t fi = begin; fi < end; ++fi) {
      const auto f = static_cast<std::uint32_t>(fi);
      for (std::uint32_t k = 0; k < 3; ++k) {
        // h = (v_k -> v_k+1) splits into A = (v_k -> m_k) in child k and B = (m_k -> v_k+1) in
        // child k + 1; its twin (in face g, corner l) into C = (v_k+1 -> m_k), D = (m_k -> v_k).
        const std::uint32_t tw = t.twin[3 * f + k];
        const std::uint32_t A = 3 * (4 * f + k), B = 3 * (4 * f + (k + 1) % 3) + 2;
        if (tw == kNone) {
          n.twin[A] = n.twin[B] = kNone;
        } else {
          const std::uint32_t g = tw / 3, l = tw % 3;
          n.twin[A] = 3 * (4 * g + (l + 1) % 3) + 2;
          n.twin[B] = 3 * (4 * g + l);
        }
        // Child k's inner half-edge (m_k -> m_k+2) and the centre's (m_k+2 -> m_k).
        const std::uint32_t I = 3 * (4 * f + k) + 1, J = 3 * (4 * f + 3) + (k + 2) % 3;
        n.twin[I] = J;
        n.twin[J] = I;
      }
    }
  });
  n.out.resize(V + edge_count);
  n.valence.resize(V + edge_count);
  n.boundary.resize(V + edge_count);
  parallel_for(V, std::size_t(1) << 15, [&](std::size_t begin, std::size_t end) {
    for (std::size_t v = begin; v < end; ++v) {
      const std::uint32_t h = t.out[v];
      // Old vertices keep their valence; their outgoing half-edge's first half is (v -> m), and
      // 3f + k -> 3 (4f + k) keeps the order, so the smallest stays the smallest.
      n.out[v] = h == kNone ? kNone : 3 * (4 * (h / 3) + h % 3);
      n.valence[v] = t.valence[v];
      n.boundary[v] = t.boundary[v];
    }
  });
  parallel_for(t.twin.size(), std::size_t(1) << 15, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const auto h = static_cast<std::uint32_t>(i);
      const std::uint32_t tw = t.twin[h];
      if (tw != kNone && tw < h) continue;
      const std::size_t m = V + edge_of[h];
      const std::uint32_t f = h / 3, k = h % 3;
      n.boundary[m] = tw == kNone ? 1 : 0;
      n.valence[m] = tw == kNone ? 4 : 6;
      n.out[m] = 3 * (4 * f + (k + 1) % 3) + 2;  // (m -> v_k+1): without a twin on a boundary
    }
  });
  return n;
}

// One level of subdivision with C channels per vertex: 3 (position) or 6 (position, colour).
template <int C>
class Level {
 public:
  using P = std::array<double, C>;

  Level(const Arrays& in, const Topology& t, double omega) : in_(in), t_(t), omega_(omega) {}

  // Fills `out` (positions, colours, faces) and the edge numbering of `in`.
  void run(Arrays& out, std::vector<std::uint32_t>& edge_of, std::size_t& edge_count) {
    const std::vector<Triangle>& faces = in_.faces;
    const std::size_t V = in_.positions.size(), F = faces.size(), H = 3 * F;

    // Edges, numbered in the order of their first half-edge.
    edge_of.resize(H);
    std::uint32_t E = 0;
    for (std::uint32_t h = 0; h < H; ++h) {
      const std::uint32_t tw = t_.twin[h];
      edge_of[h] = (tw == kNone || h < tw) ? E++ : edge_of[tw];
    }
    edge_count = E;

    prepare_centres();

    out.positions.resize(V + E);
    std::copy(in_.positions.begin(), in_.positions.end(), out.positions.begin());
    if constexpr (C == 6) {
      out.colors.resize(V + E);
      std::copy(in_.colors.begin(), in_.colors.end(), out.colors.begin());
    }
    parallel_for(H, std::size_t(1) << 14, [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        const auto h = static_cast<std::uint32_t>(i);
        const std::uint32_t tw = t_.twin[h];
        if (tw != kNone && tw < h) continue;
        const P x = edge_point(h);
        const std::size_t m = V + edge_of[h];
        for (int c = 0; c < 3; ++c) {
          const auto f = static_cast<float>(x[c]);
          if (!std::isfinite(f)) {
            fail("the new vertex on edge (", origin_of(faces, h), ", ", target_of(faces, h),
                 ") does not fit in a float (coordinates too large)");
          }
          out.positions[m][c] = f;
        }
        if constexpr (C == 6)
          for (int c = 0; c < 3; ++c)
            out.colors[m][c] = static_cast<float>(std::clamp(x[3 + c], 0.0, 1.0));
      }
    });

    out.faces.resize(4 * F);
    parallel_for(F, std::size_t(1) << 15, [&](std::size_t begin, std::size_t end) {
      for (std::size_t f = begin; f < end; ++f) {
        const Triangle& v = faces[f];
        const std::uint32_t m0 = static_cast<std::uint32_t>(V + edge_of[3 * f]),
                            m1 = static_cast<std::uint32_t>(V + edge_of[3 * f + 1]),
                            m2 = static_cast<std::uint32_t>(V + edge_of[3 * f + 2]);
        out.faces[4 * f] = {v[0], m0, m2};
        out.faces[4 * f + 1] = {v[1], m1, m0};
        out.faces[4 * f + 2] = {v[2], m2, m1};
        out.faces[4 * f + 3] = {m0, m1, m2};
      }
    });
  }

 private:
  P load(std::uint32_t v) const {
    P p;
    const Vec3f& x = in_.positions[v];
    for (int c = 0; c < 3; ++c) p[c] = x[c];
    if constexpr (C == 6) {
      const Vec3f& col = in_.colors[v];
      for (int c = 0; c < 3; ++c) p[3 + c] = col[c];
    }
    return p;
  }
  static void axpy(P& acc, double w, const P& p) {
    for (int c = 0; c < C; ++c) acc[c] += w * p[c];
  }
  std::uint32_t origin(std::uint32_t h) const { return origin_of(in_.faces, h); }
  std::uint32_t target(std::uint32_t h) const { return target_of(in_.faces, h); }

  // The Fourier sums of every interior extraordinary vertex's ring q_0..q_K-1 (started at its
  // `out` half-edge, turning by twin(prev(h))): S = sum q_i, F_m = sum q_i e^(2 pi i m i / K) for
  // m = 1, 2, and the ring position of each of its outgoing half-edges.
  void prepare_centres() {
    const std::size_t V = in_.positions.size();
    slot_.assign(V, kNone);
    std::vector<std::uint32_t> centres;
    for (std::uint32_t v = 0; v < V; ++v)
      if (!t_.boundary[v] && t_.valence[v] != 6 && t_.valence[v] != 0) {
        slot_[v] = static_cast<std::uint32_t>(centres.size());
        centres.push_back(v);
      }
    sums_.assign(centres.size(), {});
    if (centres.empty()) return;
    trig_.assign(kTrigTable + 1, {});
    for (std::uint32_t v : centres) {
      const std::uint32_t K = t_.valence[v];
      if (K > kTrigTable || !trig_[K].empty()) continue;
      for (std::uint32_t j = 0; j < K; ++j) {
        const double a = 2 * kPi * j / K;
        trig_[K].push_back({std::cos(a), std::sin(a)});
      }
    }
    ring_pos_.resize(t_.twin.size());
    parallel_for(centres.size(), 256, [&](std::size_t begin, std::size_t end) {
      for (std::size_t s = begin; s < end; ++s) {
        const std::uint32_t v = centres[s], K = t_.valence[v];
        Sums& sum = sums_[s];
        sum = {};
        std::uint32_t g = t_.out[v];
        for (std::uint32_t j = 0; j < K; ++j) {
          ring_pos_[g] = j;
          const P q = load(target(g));
          const auto [c1, s1] = trig(K, j);
          const auto [c2, s2] = trig(K, (2 * j) % K);
          axpy(sum.s, 1, q);
          axpy(sum.c1, c1, q);
          axpy(sum.s1, s1, q);
          axpy(sum.c2, c2, q);
          axpy(sum.s2, s2, q);
          g = t_.twin[prev_he(g)];
        }
      }
    });
  }

  // cos and sin of 2 pi j / K, from a table for the usual valences.
  std::pair<double, double> trig(std::uint32_t K, std::uint32_t j) const {
    if (K <= kTrigTable) return trig_[K][j];
    const double a = 2 * kPi * j / K;
    return {std::cos(a), std::sin(a)};
  }

  // The Zorin-Schroeder-Sweldens point of the extraordinary vertex v = origin(h) for the edge h:
  // 3/4 v + sum_j s_(j - j0) q_j with s_m = (1/4 + cos(2 pi m/K) + beta cos(4 pi m/K)) / K.
  P centre_point(std::uint32_t h) const {
    const std::uint32_t v = origin(h), K = t_.valence[v], j0 = ring_pos_[h];
    const Sums& sum = sums_[slot_[v]];
    const double beta = K == 3 ? 0.0 : K == 4 ? 0.25 : 0.5;
    const auto [c1, s1] = trig(K, j0);
    const auto [c2, s2] = trig(K, (2 * j0) % K);
    const P centre = load(v);
    P x;
    for (int c = 0; c < C; ++c) {
      const double ring = 0.25 * sum.s[c] + c1 * sum.c1[c] + s1 * sum.s1[c] +
                          beta * (c2 * sum.c2[c] + s2 * sum.s2[c]);
      x[c] = 0.75 * centre[c] + ring / K;
    }
    return x;
  }

  // The tail across the edge of half-edge g: the third corner of the face on g's other side, or
  // the reflection of g's own third corner through the edge's midpoint where there is none.
  P tail(std::uint32_t g) const {
    const std::uint32_t r = t_.twin[g];
    if (r != kNone) return load(target(next_he(r)));
    P x = load(origin(g));
    axpy(x, 1, load(target(g)));
    axpy(x, -1, load(target(next_he(g))));
    return x;
  }

  P edge_point(std::uint32_t h) const {
    const std::uint32_t a1 = origin(h), a2 = target(h), tw = t_.twin[h];
    const P p1 = load(a1), p2 = load(a2);
    P mid, detail{};
    for (int c = 0; c < C; ++c) mid[c] = 0.5 * (p1[c] + p2[c]);
    double w = omega_;
    if (tw == kNone) {
      // The boundary neighbours: p0 before a1 (turn round a1 to its incoming boundary
      // half-edge) and p3 after a2 (a2's outgoing boundary half-edge).
      std::uint32_t g = prev_he(h);
      for (std::uint32_t guard = 0; t_.twin[g] != kNone && guard <= t_.valence[a1]; ++guard)
        g = prev_he(t_.twin[g]);
      detail = p1;
      axpy(detail, 1, p2);
      axpy(detail, -1, load(origin(g)));
      axpy(detail, -1, load(target(t_.out[a2])));
    } else if (slot_[a1] == kNone && slot_[a2] == kNone) {
      axpy(detail, 2, load(target(next_he(h))));
      axpy(detail, 2, load(target(next_he(tw))));
      for (std::uint32_t g : {next_he(h), prev_he(h), next_he(tw), prev_he(tw)})
        axpy(detail, -1, tail(g));
    } else {
      P x{};
      int n = 0;
      if (slot_[a1] != kNone) axpy(x, 1, centre_point(h)), ++n;
      if (slot_[a2] != kNone) axpy(x, 1, centre_point(tw)), ++n;
      for (int c = 0; c < C; ++c) detail[c] = x[c] / n - mid[c];
      w = 16 * omega_;
    }
    P x;
    for (int c = 0; c < C; ++c) x[c] = mid[c] + w * detail[c];
    return x;
  }

  struct Sums {
    P s{}, c1{}, s1{}, c2{}, s2{};
  };

  const Arrays& in_;
  const Topology& t_;
  double omega_;
  std::vector<std::uint32_t> slot_;      // per vertex: its entry in sums_, kNone if not a centre
  std::vector<Sums> sums_;               // per interior extraordinary vertex
  std::vector<std::uint32_t> ring_pos_;  // per half-edge out of such a vertex: its ring position
  static constexpr std::uint32_t kTrigTable = 64;
  std::vector<std::vector<std::pair<double, double>>> trig_;  // [K][j] for K <= kTrigTable
};

void validate(const Arrays& m, const SubdivisionOptions& o) {
  if (o.iterations < 0) fail("iterations must be >= 0, got ", o.iterations);
  if (!std::isfinite(o.omega) || o.omega < 0 || o.omega > 0.125) {
    fail("omega must be finite and in [0, 1/8], got ", o.omega);
  }
  const std::size_t V = m.positions.size();
  if (V >= kNone) fail("the mesh has ", V, " vertices, more than 32-bit indices allow");
  if (!m.colors.empty() && m.colors.size() != V)
    fail("the mesh has ", m.colors.size(), " colours for ", V, " vertices");
  if (!m.normals.empty() && m.normals.size() != V)
    fail("the mesh has ", m.normals.size(), " normals for ", V, " vertices");
  for (std::size_t v = 0; v < V; ++v) {
    const Vec3f& p = m.positions[v];
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]))
      fail("vertex ", v, " has a non-finite coordinate");
  }
  for (std::size_t v = 0; v < m.colors.size(); ++v) {
    const Vec3f& c = m.colors[v];
    if (!std::isfinite(c[0]) || !std::isfinite(c[1]) || !std::isfinite(c[2]))
      fail("the colour of vertex ", v, " is not finite");
  }
  if (m.faces.size() > kMaxTopologyFaces)
    fail("the mesh has ", m.faces.size(), " faces, more than ", kMaxTopologyFaces);
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    const Triangle& t = m.faces[f];
    for (std::uint32_t v : t)
      if (v >= V) {
        fail("face ", f, " refers to vertex ", v, ", but the mesh has ", V, " vertices");
      }
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) {
      fail("face ", f, " is degenerate: it repeats vertex ",
           t[0] == t[1] || t[0] == t[2] ? t[0] : t[1]);
    }
  }
}

}  // namespace

std::vector<double> butterfly_vertex_weights(int valence) {
  if (valence < 3) {
    throw std::invalid_argument("butterfly_vertex_weights: the valence must be >= 3, got " +
                                std::to_string(valence));
  }
  const auto K = static_cast<std::size_t>(valence);
  if (K == 3) return {5.0 / 12, -1.0 / 12, -1.0 / 12};
  if (K == 4) return {3.0 / 8, 0, -1.0 / 8, 0};
  std::vector<double> s(K);
  for (std::size_t j = 0; j < K; ++j)
    s[j] = (0.25 + std::cos(2 * kPi * double(j) / double(K)) +
            0.5 * std::cos(2 * kPi * double((2 * j) % K) / double(K))) /
           double(K);
  return s;
}

Arrays butterfly_subdivide(const Arrays& mesh, const SubdivisionOptions& options,
                           SubdivisionReport* report) {
  validate(mesh, options);
  const std::size_t V = mesh.positions.size(), F = mesh.faces.size();
  Topology topo = build_topology(mesh.faces, V);

  SubdivisionReport r;
  r.vertices_before = V;
  r.faces_before = F;
  for (std::uint32_t tw : topo.twin) r.boundary_edges += tw == kNone;
  r.edges_before = (3 * F + r.boundary_edges) / 2;
  for (std::size_t v = 0; v < V; ++v)
    r.extraordinary_vertices += !topo.boundary[v] && topo.valence[v] != 6 && topo.valence[v] != 0;
  r.iterations = options.iterations;

  if (options.iterations == 0) {
    r.vertices_after = V;
    r.faces_after = F;
    if (report) *report = r;
    return mesh;
  }
  if (F == 0) fail("the mesh has no faces (a point cloud cannot be subdivided)");

  // Output size: per level V' = V + E, E' = 2E + 3F, F' = 4F (exact for a manifold).
  const std::size_t limit = std::min(options.max_output_faces, kHardMaxFaces);
  std::size_t v = V, e = r.edges_before, f = F;
  for (int i = 0; i < options.iterations; ++i) {
    if (f > limit / 4) {
      fail(options.iterations, " iterations on ", F, " faces would give more than ", limit,
           " faces (SubdivisionOptions::max_output_faces, at most 2^31)");
    }
    v += e;
    e = 2 * e + 3 * f;
    f *= 4;
  }
  if (v >= kNone) fail("the output would have ", v, " vertices, more than 32-bit indices allow");

  Arrays level;
  const Arrays* src = &mesh;
  const bool colours = mesh.has_colors();
  for (int i = 0; i < options.iterations; ++i) {
    Arrays next;
    std::vector<std::uint32_t> edge_of;
    std::size_t edges = 0;
    if (colours)
      Level<6>(*src, topo, options.omega).run(next, edge_of, edges);
    else
      Level<3>(*src, topo, options.omega).run(next, edge_of, edges);
    if (i + 1 < options.iterations) topo = derive_topology(topo, src->faces.size(), edge_of, edges);
    level = std::move(next);
    src = &level;
  }
  if (mesh.has_normals()) level.normals = vertex_normals(level);

  r.vertices_after = level.positions.size();
  r.faces_after = level.faces.size();
  if (report) *report = r;
  return level;
}

}  // namespace fusion::mesh
