#include "mesh/fit.hpp"

#include "mesh/fit_detail.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>

#include "mesh/metrics.hpp"
#include "mesh/topology.hpp"
#include "mesh/vec3.hpp"

namespace fusion::mesh {
namespace {

using namespace vec;
using fitk::FitFeature;
using fitk::FitVertex;

using fit_detail::kPi;
using fit_detail::normalized;
using fit_detail::parallel_ranges;
using fit_detail::thread_count;
using fit_detail::FaceGeometry;
using fit_detail::require_one_per_vertex;

bool finite3(const Vec3f& v) {
  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

void require(bool ok, const std::string& field, const std::string& expected, double value) {
  if (ok) return;
  std::string msg = "FitOptions.";
  msg += field;
  msg += " must be ";
  msg += expected;
  msg += ", got ";
  msg += num(value);
  throw std::invalid_argument(msg);
}

// The validated topology: usable faces, ordered fans and rings.
struct Fans {
  std::vector<Triangle> faces;
  std::vector<std::uint32_t> fan_begin, fan, ring_begin, ring;
  std::vector<std::uint8_t> boundary;
};

Fans build_fans(const Arrays& mesh, double* mean_edge) {
  const std::size_t nv = mesh.positions.size();
  Fans t;
  t.faces.reserve(mesh.faces.size());
  std::vector<std::uint32_t> original;  // index in mesh.faces of each kept face
  original.reserve(mesh.faces.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const Triangle& tri = mesh.faces[f];
    if (tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2]) continue;
    t.faces.push_back(tri);
    original.push_back(static_cast<std::uint32_t>(f));
  }
  if (t.faces.empty())
    throw std::invalid_argument(
        "surface fitting: every face repeats a vertex index; there is no surface to fit");

  // Edges: at most two faces, opposite directions.
  const topology::Edges edges = topology::build_edges(t.faces);
  double sum = 0;
  for (std::size_t g = 0; g < edges.count(); ++g) {
    const topology::HalfEdge* h = edges.begin(g);
    const auto edge_name = [&] {
      std::string s = "edge (";
      s += std::to_string(h->lo);
      s += ", ";
      s += std::to_string(h->hi);
      s += ")";
      return s;
    };
    if (edges.size(g) > 2) {
      std::string msg = "surface fitting needs a manifold mesh: ";
      msg += edge_name();
      msg += " has ";
      msg += std::to_string(edges.size(g));
      msg += " faces; run mesh::repair() first";
      throw std::invalid_argument(msg);
    }
    if (edges.size(g) == 2 && h[0].forward == h[1].forward) {
      std::string msg = "surface fitting needs a consistently oriented mesh: faces ";
      msg += std::to_string(original[h[0].face]);
      msg += " and ";
      msg += std::to_string(original[h[1].face]);
      msg += " both run the same way along ";
      msg += edge_name();
      msg += "; run mesh::repair() first";
      throw std::invalid_argument(msg);
    }
    sum += std::sqrt(dist2(to_d(mesh.positions[h->lo]), to_d(mesh.positions[h->hi])));
  }
  *mean_edge = edges.count() ? sum / static_cast<double>(edges.count()) : 0.0;

  // Incident faces.
  std::vector<std::uint32_t> begin(nv + 1, 0);
  for (const Triangle& f : t.faces)
    for (std::uint32_t v : f) ++begin[v + 1];
  for (std::size_t v = 0; v < nv; ++v) begin[v + 1] += begin[v];
  std::vector<std::uint32_t> incident(begin[nv]);
  {
    std::vector<std::uint32_t> fill(begin.begin(), begin.end() - 1);
    for (std::uint32_t f = 0; f < t.faces.size(); ++f)
      for (std::uint32_t v : t.faces[f]) incident[fill[v]++] = f;
  }

  // Order each fan: face (v, a, b) counter-clockwise is the wedge a -> b; the next wedge starts
  // at b. A boundary fan starts at the wedge whose a ends no other wedge.
  t.fan_begin = begin;
  t.fan.resize(incident.size());
  t.ring_begin.assign(nv + 1, 0);
  t.boundary.assign(nv, 0);
  std::vector<std::uint32_t> ring_count(nv, 0);
  std::vector<std::uint32_t> wa, wb, wf;
  std::vector<std::uint8_t> used;
  std::vector<std::uint32_t> ring_tmp;
  ring_tmp.reserve(incident.size() + nv);
  std::vector<std::uint32_t> ring_start(nv, 0);
  for (std::uint32_t v = 0; v < nv; ++v) {
    const std::uint32_t d = begin[v + 1] - begin[v];
    ring_start[v] = static_cast<std::uint32_t>(ring_tmp.size());
    if (d == 0) continue;
    wa.clear(), wb.clear(), wf.clear();
    for (std::uint32_t k = begin[v]; k < begin[v + 1]; ++k) {
      const Triangle& f = t.faces[incident[k]];
      const int c = topology::corner_of(f, v);
      wa.push_back(f[(c + 1) % 3]);
      wb.push_back(f[(c + 2) % 3]);
      wf.push_back(incident[k]);
    }
    std::uint32_t start = 0;
    bool open = false;
    for (std::uint32_t i = 0; i < d && !open; ++i) {
      bool ends_other = false;
      for (std::uint32_t j = 0; j < d; ++j) ends_other = ends_other || wb[j] == wa[i];
      if (!ends_other) start = i, open = true;
    }
    used.assign(d, 0);
    std::uint32_t cur = start, visited = 0;
    for (;;) {
      used[cur] = 1;
      t.fan[begin[v] + visited] = wf[cur];
      ++visited;
      ring_tmp.push_back(wa[cur]);
      std::uint32_t next = d;
      for (std::uint32_t j = 0; j < d; ++j)
        if (wa[j] == wb[cur]) next = j;
      if (next == d) {
        if (open) ring_tmp.push_back(wb[cur]);  // the fan's last spoke
        break;
      }
      if (used[next]) break;  // closed the cycle
      cur = next;
    }
    if (visited != d) {
      std::string msg = "surface fitting needs a manifold mesh: the faces around vertex ";
      msg += std::to_string(v);
      msg += " form more than one fan; run mesh::repair() first";
      throw std::invalid_argument(msg);
    }
    t.boundary[v] = open ? 1 : 0;
  }
  t.ring = std::move(ring_tmp);
  for (std::uint32_t v = 0; v < nv; ++v) t.ring_begin[v] = ring_start[v];
  t.ring_begin[nv] = static_cast<std::uint32_t>(t.ring.size());
  return t;
}

// Breadth-first rings 1..max_rings of v over the neighbour lists, at most kMaxFit points.
// They go to out[0..], level_end[l] = how many after ring l + 1. `seen` (one per thread) marks
// what this search met with a fresh generation number.
struct Seen {
  std::vector<std::uint32_t> mark;
  std::uint32_t generation = 0;
  void next(std::size_t nv) {
    if (mark.size() != nv || generation == UINT32_MAX) mark.assign(nv, 0), generation = 0;
    ++generation;
  }
};

// Sets kFlagRingLeads where the vertex's first ring_count fit points are its 1-ring in ring order
// (side masks aside), as the candidates of a manifold ring always are.
void mark_ring_leads(FitVertex& fv, const std::vector<std::uint32_t>& fit,
                     const std::vector<std::uint32_t>& ring) {
  fv.flags &= ~fitk::kFlagRingLeads;
  if (fv.fit_end0 - fv.fit_begin < fv.ring_count) return;
  for (std::uint32_t i = 0; i < fv.ring_count; ++i)
    if ((fit[fv.fit_begin + i] & fitk::kIndexMask) != ring[fv.ring_begin + i]) return;
  fv.flags |= fitk::kFlagRingLeads;
}

void ring_search(std::uint32_t v, int max_rings, const std::vector<std::uint32_t>& ring_begin,
                 const std::vector<std::uint32_t>& ring, Seen& seen,
                 std::uint32_t (&level_end)[fitk::kMaxLevels], std::uint32_t* out) {
  seen.next(ring_begin.size() - 1);
  std::vector<std::uint32_t>& stamp = seen.mark;
  const std::uint32_t v_mark = seen.generation;
  std::uint32_t n = 0;
  stamp[v] = v_mark;
  std::uint32_t prev_begin = 0, prev_end = 0;
  // Level 1 comes from v's ring; later levels from the previous level's points (in `out`).
  for (int level = 0; level < static_cast<int>(fitk::kMaxLevels); ++level) {
    if (level < max_rings) {
      if (level == 0) {
        for (std::uint32_t k = ring_begin[v]; k < ring_begin[v + 1] && n < fitk::kMaxFit; ++k) {
          const std::uint32_t q = ring[k];
          if (stamp[q] == v_mark) continue;
          stamp[q] = v_mark;
          out[n++] = q;
        }
      } else {
        for (std::uint32_t i = prev_begin; i < prev_end && n < fitk::kMaxFit; ++i) {
          const std::uint32_t u = out[i];
          for (std::uint32_t k = ring_begin[u]; k < ring_begin[u + 1] && n < fitk::kMaxFit; ++k) {
            const std::uint32_t q = ring[k];
            if (stamp[q] == v_mark) continue;
            stamp[q] = v_mark;
            out[n++] = q;
          }
        }
      }
    }
    prev_begin = level == 0 ? 0 : prev_end;
    prev_end = n;
    level_end[level] = n;
  }
}

// --- anisotropic classification -------------------------------------------------------------

// One vertex's sides: 1 (regular), 2 (crease), 3 (corner), 4+ (too many: fixed).
struct Sides {
  int count = 1;
  D3 normal[3];
  std::uint32_t ref_face[3] = {0, 0, 0};
  std::uint32_t cut_slot[2] = {0, 0};
};

Sides classify(const FitInputs& in, const FaceGeometry& g, std::uint32_t v, double cos_crease) {
  Sides s;
  const std::uint32_t fb = in.fan_begin[v], d = in.fan_begin[v + 1] - fb;
  const auto face = [&](std::uint32_t i) { return in.fan[fb + (i % d)]; };
  const auto weighted = [&](std::uint32_t i) {
    const std::uint32_t f = face(i);
    return scale(g.normal[f], g.area[f] + 1e-12);
  };
  // Cuts: slot i is the edge (v, ring[i]) between fan faces i - 1 and i.
  std::uint32_t cuts[fitk::kMaxRing];
  std::uint32_t nc = 0;
  for (std::uint32_t i = 0; i < d && d <= fitk::kMaxRing; ++i)
    if (dot(g.normal[face(i + d - 1)], g.normal[face(i)]) < cos_crease) cuts[nc++] = i;
  // Sector j: fan faces [cuts[j], cuts[j + 1]) cyclically; merge similar neighbours.
  const auto sector_normal = [&](std::uint32_t j) {
    const std::uint32_t from = cuts[j], to = cuts[(j + 1) % nc];
    const std::uint32_t len = to > from ? to - from : to + d - from;
    D3 sum{0, 0, 0};
    for (std::uint32_t i = 0; i < len; ++i) sum = add(sum, weighted(from + i));
    return normalized(sum);
  };
  while (nc >= 2) {
    double best = -2;
    std::uint32_t best_j = 0;
    for (std::uint32_t j = 0; j < nc; ++j) {
      const double c = dot(sector_normal(j), sector_normal((j + 1) % nc));
      if (c > best) best = c, best_j = j;
    }
    if (!(best > cos_crease)) break;
    const std::uint32_t drop = (best_j + 1) % nc;  // the cut between sectors best_j and next
    for (std::uint32_t j = drop; j + 1 < nc; ++j) cuts[j] = cuts[j + 1];
    --nc;
  }
  if (nc < 2) {
    D3 sum{0, 0, 0};
    for (std::uint32_t i = 0; i < d; ++i) sum = add(sum, weighted(i));
    s.count = 1;
    s.normal[0] = normalized(sum);
    double best = -2;
    for (std::uint32_t i = 0; i < d; ++i) {
      const double c = dot(g.normal[face(i)], s.normal[0]);
      if (c > best) best = c, s.ref_face[0] = face(i);
    }
    return s;
  }
  s.count = static_cast<int>(nc);
  if (nc > 3) return s;
  for (std::uint32_t j = 0; j < nc; ++j) {
    s.normal[j] = sector_normal(j);
    const std::uint32_t from = cuts[j], to = cuts[(j + 1) % nc];
    const std::uint32_t len = to > from ? to - from : to + d - from;
    double best = -2;
    for (std::uint32_t i = 0; i < len; ++i) {
      const double c = dot(g.normal[face(from + i)], s.normal[j]);
      if (c > best) best = c, s.ref_face[j] = face(from + i);
    }
  }
  if (nc == 2) {
    s.cut_slot[0] = cuts[0];
    s.cut_slot[1] = cuts[1];
  }
  return s;
}

// Not classified for features (anisotropic mode): fixed vertices and boundary ones, which keep
// their whole fit set and only move along their normal.
bool fixed_for_fit(const FitVertex& fv) {
  return (fv.flags & (fitk::kFlagBoundary | fitk::kFlagIsolated | fitk::kFlagHighValence)) != 0;
}

}  // namespace

void validate_fit_options(const FitOptions& o) {
  require(o.mode == FitMode::Isotropic || o.mode == FitMode::Anisotropic, "mode",
          "Isotropic or Anisotropic", static_cast<double>(static_cast<int>(o.mode)));
  require(o.iterations >= 0, "iterations", ">= 0", o.iterations);
  require(std::isfinite(o.tolerance) && o.tolerance >= 0, "tolerance", "finite and >= 0",
          o.tolerance);
  require(std::isfinite(o.max_move) && o.max_move > 0 && o.max_move <= 100, "max_move",
          "in (0, 100]", o.max_move);
  require(o.points_per_unknown >= 1 && o.points_per_unknown <= 10, "points_per_unknown",
          "in [1, 10]", o.points_per_unknown);
  require(std::isfinite(o.relaxation) && o.relaxation > 0 && o.relaxation <= 1, "relaxation",
          "in (0, 1]", o.relaxation);
  require((std::isfinite(o.weight_sigma) && o.weight_sigma >= 0.1) || o.weight_sigma == 0,
          "weight_sigma", "0 or at least 0.1", o.weight_sigma);
  require(std::isfinite(o.stop_fraction) && o.stop_fraction >= 0 && o.stop_fraction < 1,
          "stop_fraction", "in [0, 1)", o.stop_fraction);
  require(std::isfinite(o.fidelity) && o.fidelity >= 0 && o.fidelity < 1, "fidelity", "in [0, 1)",
          o.fidelity);
  require(o.max_rings >= 1 && o.max_rings <= static_cast<int>(fitk::kMaxLevels), "max_rings",
          "1, 2 or 3", o.max_rings);
  require(std::isfinite(o.crease_angle_deg) && o.crease_angle_deg > 0 && o.crease_angle_deg < 180,
          "crease_angle_deg", "in (0, 180)", o.crease_angle_deg);
  require(std::isfinite(o.aniso_radius) && o.aniso_radius > 0, "aniso_radius", "finite and > 0",
          o.aniso_radius);
  require(o.normal_filter_passes >= 0 && o.normal_filter_passes <= 20, "normal_filter_passes",
          "in [0, 20]", o.normal_filter_passes);
  require(std::isfinite(o.normal_weight_deg) && o.normal_weight_deg >= 0 &&
              o.normal_weight_deg < 180,
          "normal_weight_deg", "in [0, 180)", o.normal_weight_deg);
  require(std::isfinite(o.robust_scale) && o.robust_scale >= 0, "robust_scale",
          "finite and >= 0", o.robust_scale);
  require(o.normal_update_passes >= 0 && o.normal_update_passes <= 10, "normal_update_passes",
          "in [0, 10]", o.normal_update_passes);
  require(std::isfinite(o.normal_update_from) && o.normal_update_from >= 0, "normal_update_from",
          "finite and >= 0", o.normal_update_from);
  require(std::isfinite(o.normal_update_full) && o.normal_update_full > o.normal_update_from,
          "normal_update_full", "finite and above normal_update_from", o.normal_update_full);
  require(std::isfinite(o.noise_radius) && o.noise_radius >= 0 && o.noise_radius <= 10,
          "noise_radius", "in [0, 10]", o.noise_radius);
  require(std::isfinite(o.normal_sigma_deg) && o.normal_sigma_deg > 0 && o.normal_sigma_deg < 180,
          "normal_sigma_deg", "in (0, 180)", o.normal_sigma_deg);
}

FitInputs build_fit_inputs(const Arrays& mesh, const FitOptions& options) {
  validate_fit_options(options);
  const std::size_t nv = mesh.positions.size();
  if (mesh.faces.empty())
    throw std::invalid_argument(
        "surface fitting: the mesh has no faces (a point cloud?); it needs a triangle mesh");
  if (nv > fitk::kIndexMask) {
    std::string msg = "surface fitting: too many vertices (";
    msg += std::to_string(nv);
    msg += ", at most ";
    msg += std::to_string(fitk::kIndexMask);
    msg += ")";
    throw std::invalid_argument(msg);
  }
  for (std::size_t v = 0; v < nv; ++v) {
    if (!finite3(mesh.positions[v])) {
      std::string msg = "surface fitting: vertex ";
      msg += std::to_string(v);
      msg += " has a non-finite coordinate";
      throw std::invalid_argument(msg);
    }
  }
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (std::uint32_t v : mesh.faces[f]) {
      if (v >= nv) {
        std::string msg = "surface fitting: face ";
        msg += std::to_string(f);
        msg += " has vertex index ";
        msg += std::to_string(v);
        msg += ", out of range for ";
        msg += std::to_string(nv);
        msg += " vertices";
        throw std::invalid_argument(msg);
      }
    }
  }

  FitInputs in;
  in.options = options;
  double mean_edge = 0;
  Fans t = build_fans(mesh, &mean_edge);
  in.scale = mean_edge > 0 && std::isfinite(mean_edge) ? mean_edge : 1.0;
  D3 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
        std::numeric_limits<double>::infinity()};
  D3 hi = scale(lo, -1);
  for (const Vec3f& p : mesh.positions)
    for (int k = 0; k < 3; ++k)
      lo[k] = std::min(lo[k], double(p[k])), hi[k] = std::max(hi[k], double(p[k]));
  in.origin = scale(add(lo, hi), 0.5);

  in.faces = std::move(t.faces);
  in.fan_begin = std::move(t.fan_begin);
  in.fan = std::move(t.fan);
  in.ring = std::move(t.ring);

  in.vertices.resize(nv);
  for (std::uint32_t v = 0; v < nv; ++v) {
    FitVertex& fv = in.vertices[v];
    fv = FitVertex{};
    fv.ring_begin = t.ring_begin[v];
    fv.ring_count = t.ring_begin[v + 1] - t.ring_begin[v];
    fv.feature = fitk::kNoFeature;
    if (in.fan_begin[v + 1] == in.fan_begin[v]) fv.flags |= fitk::kFlagIsolated;
    if (t.boundary[v]) {
      fv.flags |= fitk::kFlagBoundary | (options.fix_boundary ? fitk::kFlagPinned : 0u);
      ++in.boundary_vertices;
    }
    if (fv.ring_count > fitk::kMaxRing) fv.flags |= fitk::kFlagHighValence;
  }

  // Fit candidates: count, prefix sum, fill.
  const unsigned threads = thread_count(options);
  std::vector<std::uint32_t> count(nv + 1, 0);
  in.candidate_end.resize(nv);
  std::vector<Seen> stamps(threads);
  parallel_ranges(nv, threads, [&](unsigned th, std::size_t b, std::size_t e) {
    Seen& stamp = stamps[th];
    std::uint32_t buf[fitk::kMaxFit];
    for (std::size_t v = b; v < e; ++v) {
      std::uint32_t ends[fitk::kMaxLevels];
      ring_search(static_cast<std::uint32_t>(v), options.max_rings, t.ring_begin, in.ring, stamp,
                  ends, buf);
      count[v + 1] = ends[fitk::kMaxLevels - 1];
      in.candidate_end[v] = {ends[0], ends[1], ends[2]};
    }
  });
  for (std::size_t v = 0; v < nv; ++v) count[v + 1] += count[v];
  in.candidates.resize(count[nv]);
  parallel_ranges(nv, threads, [&](unsigned th, std::size_t b, std::size_t e) {
    Seen& stamp = stamps[th];
    for (std::size_t v = b; v < e; ++v) {
      std::uint32_t ends[fitk::kMaxLevels];
      ring_search(static_cast<std::uint32_t>(v), options.max_rings, t.ring_begin, in.ring, stamp,
                  ends, in.candidates.data() + count[v]);
      for (std::uint32_t l = 0; l < fitk::kMaxLevels; ++l)
        in.candidate_end[v][l] = count[v] + ends[l];
      FitVertex& fv = in.vertices[v];
      fv.fit_begin = count[v];
      fv.fit_end0 = in.candidate_end[v][0];
      fv.fit_end1 = in.candidate_end[v][1];
      fv.fit_end2 = in.candidate_end[v][2];
    }
  });
  stamps.clear();
  if (options.mode == FitMode::Anisotropic)
    in.fit = in.candidates;  // update_fit_inputs() filters into it
  else
    in.fit = std::move(in.candidates);
  parallel_ranges(nv, threads, [&](unsigned, std::size_t b, std::size_t e) {
    for (std::size_t v = b; v < e; ++v) mark_ring_leads(in.vertices[v], in.fit, in.ring);
  });

  in.params.max_move = static_cast<float>(options.max_move);
  in.params.relaxation = static_cast<float>(options.relaxation);
  in.params.weight_falloff =
      options.weight_sigma > 0
          ? static_cast<float>(1.0 / (2 * options.weight_sigma * options.weight_sigma))
          : 0.0f;
  in.params.min_fit_points =
      static_cast<std::uint32_t>(options.points_per_unknown) * fitk::kQuadricUnknowns;
  in.params.vertex_count = static_cast<std::uint32_t>(nv);
  // The first step fits plainly (its moves give the noise estimate); adapt_to_noise() then sets
  // the robust scale and the normal weights.
  in.params.robust_scale = 0.0f;
  in.params.normal_falloff = 0.0f;
  if (needs_filtered_normals(options)) update_fit_inputs(in, to_fit_space(in, mesh.positions));
  return in;
}

void update_fit_inputs(FitInputs& in, const std::vector<Vec3f>& pos) {
  if (!needs_filtered_normals(in.options)) return;
  const std::size_t nv = in.vertices.size();
  require_one_per_vertex("update_fit_inputs", pos.size(), nv);
  for (std::size_t v = 0; v < nv; ++v) {
    if (!finite3(pos[v])) {
      std::string msg = "update_fit_inputs: position ";
      msg += std::to_string(v);
      msg += " is not finite";
      throw std::invalid_argument(msg);
    }
  }
  const unsigned threads = thread_count(in.options);
  const FaceGeometry g = fit_detail::face_geometry(in, pos, threads);
  if (in.options.filtered_frames) fit_detail::set_frame_normals(in, g, threads);
  if (in.options.normal_update_passes > 0) in.face_normals = g.normal;
  if (in.options.mode == FitMode::Anisotropic) fit_detail::classify_features(in, g, threads);
}

void fit_detail::classify_features(FitInputs& in, const FaceGeometry& g, unsigned threads) {
  const std::size_t nv = in.vertices.size();
  const double cos_crease = std::cos(in.options.crease_angle_deg * kPi / 180.0);
  const double inv_radius = 1 / in.options.aniso_radius;
  const double inv_angle = 1 / (1 - cos_crease);

  // Pass 1: which vertices need a feature record.
  std::vector<std::uint32_t> feature_of(nv + 1, 0);
  parallel_ranges(nv, threads, [&](unsigned, std::size_t b, std::size_t e) {
    for (std::size_t v = b; v < e; ++v) {
      if (fixed_for_fit(in.vertices[v])) continue;
      const Sides s = classify(in, g, static_cast<std::uint32_t>(v), cos_crease);
      feature_of[v + 1] = s.count == 2 || s.count == 3 ? 1 : 0;
    }
  });
  for (std::size_t v = 0; v < nv; ++v) feature_of[v + 1] += feature_of[v];
  in.features.assign(feature_of[nv], FitFeature{});

  // Pass 2: flags, features, filtered fit sets.
  parallel_ranges(nv, threads, [&](unsigned, std::size_t b, std::size_t e) {
    for (std::size_t v = b; v < e; ++v) {
      FitVertex& fv = in.vertices[v];
      fv.flags &=
          ~(fitk::kFlagCrease | fitk::kFlagCorner | fitk::kFlagFixedFeature | fitk::kFlagRingLeads);
      fv.feature = fitk::kNoFeature;
      const std::uint32_t begin = fv.fit_begin;
      const std::array<std::uint32_t, 3>& cend = in.candidate_end[v];
      if (fixed_for_fit(fv)) {
        for (std::uint32_t j = begin; j < cend[2]; ++j) in.fit[j] = in.candidates[j];
        fv.fit_end0 = cend[0], fv.fit_end1 = cend[1], fv.fit_end2 = cend[2];
        mark_ring_leads(fv, in.fit, in.ring);
        continue;
      }
      const Sides s = classify(in, g, static_cast<std::uint32_t>(v), cos_crease);
      if (s.count > 3) {
        fv.flags |= fitk::kFlagFixedFeature;
        fv.fit_end0 = fv.fit_end1 = fv.fit_end2 = begin;
        continue;
      }
      if (s.count >= 2) {
        fv.flags |= s.count == 2 ? fitk::kFlagCrease : fitk::kFlagCorner;
        fv.feature = feature_of[v];
        FitFeature& F = in.features[fv.feature];
        F = FitFeature{};
        F.sides = static_cast<std::uint32_t>(s.count);
        for (int k = 0; k < s.count; ++k)
          for (int c = 0; c < 3; ++c) F.normal[3 * k + c] = static_cast<float>(s.normal[k][c]);
        if (s.count == 2) {
          const D3 t = normalized(cross(s.normal[0], s.normal[1]));
          for (int c = 0; c < 3; ++c) F.direction[c] = static_cast<float>(t[c]);
          F.crease_slot0 = s.cut_slot[0];
          F.crease_slot1 = s.cut_slot[1];
        }
      }
      // Filter: keep candidates whose best-matching incident face is near some side's reference.
      std::uint32_t w = begin;
      std::uint32_t* ends[3] = {&fv.fit_end0, &fv.fit_end1, &fv.fit_end2};
      std::uint32_t j = begin;
      for (int level = 0; level < 3; ++level) {
        for (; j < cend[level]; ++j) {
          const std::uint32_t q = in.candidates[j];
          std::uint32_t mask = 0;
          for (int side = 0; side < s.count; ++side) {
            const std::uint32_t t0 = s.ref_face[side];
            const D3& n0 = g.normal[t0];
            double best = -2;
            std::uint32_t best_face = t0;
            for (std::uint32_t k = in.fan_begin[q]; k < in.fan_begin[q + 1]; ++k) {
              const double c = dot(g.normal[in.fan[k]], n0);
              if (c > best) best = c, best_face = in.fan[k];
            }
            const double dd = norm(sub(g.centroid[t0], g.centroid[best_face])) * inv_radius;
            const double da = (1 - best) * inv_angle;
            if (dd * dd + da * da <= 1) mask |= 1u << side;
          }
          if (mask != 0) in.fit[w++] = q | (mask << fitk::kSideShift);
        }
        *ends[level] = w;
      }
      for (std::uint32_t k = w; k < cend[2]; ++k) in.fit[k] = in.candidates[k] & fitk::kIndexMask;
      mark_ring_leads(fv, in.fit, in.ring);
    }
  });
}

std::vector<Vec3f> to_fit_space(const FitInputs& in, const std::vector<Vec3f>& world) {
  std::vector<Vec3f> out(world.size());
  const double inv = 1 / in.scale;
  for (std::size_t i = 0; i < world.size(); ++i)
    for (int k = 0; k < 3; ++k)
      out[i][k] = static_cast<float>((double(world[i][k]) - in.origin[k]) * inv);
  return out;
}

std::vector<Vec3f> from_fit_space(const FitInputs& in, const std::vector<Vec3f>& fit_space) {
  std::vector<Vec3f> out(fit_space.size());
  for (std::size_t i = 0; i < fit_space.size(); ++i)
    for (int k = 0; k < 3; ++k)
      out[i][k] = static_cast<float>(double(fit_space[i][k]) * in.scale + in.origin[k]);
  return out;
}

FitStepStats fit_step_cpu(const FitInputs& inputs, const std::vector<Vec3f>& in,
                          std::vector<Vec3f>& out) {
  const std::size_t nv = inputs.vertices.size();
  require_one_per_vertex("fit_step_cpu", in.size(), nv);
  if (&in == &out) throw std::invalid_argument("fit_step_cpu: `out` must not be `in`");
  for (std::size_t v = 0; v < nv; ++v) {
    if (!finite3(in[v])) {
      std::string msg = "fit_step_cpu: position ";
      msg += std::to_string(v);
      msg += " is not finite";
      throw std::invalid_argument(msg);
    }
  }
  out.resize(nv);
  const unsigned threads = thread_count(inputs.options);
  std::vector<FitStepStats> part(threads);
  const float* pos = in.empty() ? nullptr : in[0].data();
  const FitFeature* features = inputs.features.empty() ? nullptr : inputs.features.data();
  const float* normals = inputs.normals.size() == 3 * nv ? inputs.normals.data() : nullptr;
  if (inputs.params.frame_normals != 0u && normals == nullptr)
    throw std::invalid_argument("fit_step_cpu: frame_normals set but no normal per vertex");
  parallel_ranges(nv, threads, [&](unsigned th, std::size_t b, std::size_t e) {
    FitStepStats s;
    for (std::size_t v = b; v < e; ++v) {
      const std::uint32_t st = fitk::fit_vertex(
          static_cast<std::uint32_t>(v), inputs.params, inputs.vertices.data(), inputs.ring.data(),
          inputs.fit.data(), features, pos, out[v].data(), normals);
      count_status(s, st);
      s.max_move = std::max(s.max_move, std::sqrt(dist2(to_d(in[v]), to_d(out[v]))));
    }
    part[th] = s;  // each range runs once
  });
  FitStepStats total;
  for (const FitStepStats& p : part) {
    total.max_move = std::max(total.max_move, p.max_move);
    total.quadric += p.quadric, total.plane += p.plane, total.tangent += p.tangent;
    total.feature += p.feature, total.tangled += p.tangled, total.clamped += p.clamped;
    total.rejected += p.rejected, total.degenerate += p.degenerate, total.fixed += p.fixed;
  }
  return total;
}

void count_status(FitStepStats& s, std::uint32_t st) {
  if (st & fitk::kStatusFixed) ++s.fixed;
  if (st & fitk::kStatusQuadric) ++s.quadric;
  if (st & fitk::kStatusPlane) ++s.plane;
  if (st & fitk::kStatusTangent) ++s.tangent;
  if (st & fitk::kStatusFeature) ++s.feature;
  if (st & fitk::kStatusTangled) ++s.tangled;
  if (st & fitk::kStatusClamped) ++s.clamped;
  if (st & fitk::kStatusRejected) ++s.rejected;
  if (st & fitk::kStatusDegenerate) ++s.degenerate;
}

FitStepStats summarize_step(const std::vector<Vec3f>& in, const std::vector<Vec3f>& out,
                            const std::vector<std::uint32_t>& status) {
  if (out.size() != in.size() || status.size() != in.size())
    throw std::invalid_argument("summarize_step: positions and statuses differ in count");
  FitStepStats s;
  for (std::size_t v = 0; v < in.size(); ++v) {
    count_status(s, status[v]);
    s.max_move = std::max(s.max_move, std::sqrt(dist2(to_d(in[v]), to_d(out[v]))));
  }
  return s;
}

}  // namespace fusion::mesh
