#include "server/http/api.hpp"

#include <algorithm>
#include <sstream>

#include "server/http/api_util.hpp"
#include "server/http/errors.hpp"
#include "server/http/static_files.hpp"

namespace fusion::http {

// Routing, health, readiness and metrics (the scan and mesh-job routes: api_records.cpp).

using nlohmann::json;
using namespace detail;

proto::Pose parse_pose(const std::string& text) {
  return parse_pose_text(text);
}

std::string Request::header(const std::string& name) const {
  auto it = headers.find(name);
  return it == headers.end() ? "" : it->second;
}

Response error_response(int status, const std::string& code, const std::string& message) {
  // json_response replaces invalid UTF-8: a message echoing a client's bytes cannot throw.
  return json_response(status, {{"error", {{"code", code}, {"message", message}}}});
}

bool send_piece(std::istream& in, std::uint64_t offset, std::uint64_t length,
                const std::function<bool(const char*, std::size_t)>& write) {
  constexpr std::uint64_t kPiece = 64u << 10;
  if (length == 0) return true;
  // Pieces follow each other; only a Range request (or a retried write) moves elsewhere.
  if (in.tellg() != std::streampos(std::streamoff(offset))) {
    in.clear();
    in.seekg(std::streamoff(offset));
  }
  std::string piece(std::size_t(std::min(length, kPiece)), '\0');
  in.read(piece.data(), std::streamsize(piece.size()));
  const std::streamsize got = in.gcount();
  return got > 0 && write(piece.data(), std::size_t(got));
}

Api::Api(store::Store& store, daemon::Workers* workers, daemon::Metrics& metrics,
         std::shared_ptr<gpu::Context> context, std::string context_error)
    : store_(store),
      workers_(workers),
      metrics_(metrics),
      context_(std::move(context)),
      context_error_(std::move(context_error)) {}

Response Api::handle(const Request& request) {
  Response r;
  try {
    r = route(request);
  } catch (...) {
    r = error_from(std::current_exception(), request.method + " " + clip(request.path));
  }
  metrics_.request(request.method, r.status);
  return r;
}

// One entry of the routing table: the template's segments ("{id}" matches any one, checked
// as an id), the handler given the request and the {id} segment (empty when none), and the
// statuses the handler answers besides common_statuses().
struct Api::Route {
  const char* method;
  const char* path;
  std::vector<int> statuses;
  Response (*handle)(Api& api, const Request& r, const std::string& id);
};

const std::vector<Api::Route>& Api::table() {
  using store::Kind;
  using R = const Request&;
  using Id = const std::string&;
  // Statuses from the store's errors (errors.cpp): 404 NotFound, 409 Conflict, 507 StorageFull.
  static const std::vector<Route> t = {
      {"GET", "/healthz", {200},
       [](Api& a, R r, Id) {
         only_params(r, {});
         return a.healthz();
       }},
      {"GET", "/readyz", {200},
       [](Api& a, R r, Id) {
         only_params(r, {});
         return a.readyz();
       }},
      {"GET", "/metrics", {200},
       [](Api& a, R r, Id) {
         only_params(r, {});
         return a.metrics();
       }},
      {"GET", "/", {200, 404}, [](Api& a, R r, Id) { return a.get_static(r); }},
      {"GET", "/v1/scans", {200, 404}, [](Api& a, R r, Id) { return a.list(Kind::Scan, r); }},
      {"POST", "/v1/scans", {201, 507}, [](Api& a, R r, Id) { return a.create_scan(r); }},
      {"GET", "/v1/scans/{id}", {200, 404},
       [](Api& a, R r, Id id) { return a.get_record(Kind::Scan, id, r); }},
      {"DELETE", "/v1/scans/{id}", {204, 404},
       [](Api& a, R, Id id) { return a.remove(Kind::Scan, id); }},
      {"POST", "/v1/scans/{id}/frames", {202, 404, 409, 507},
       [](Api& a, R r, Id id) { return a.add_frame(id, r); }},
      // Bodies are read by stream.hpp; an empty one reaches the API (400 bad_stream).
      {"POST", "/v1/scans/{id}/stream", {200, 404, 409, 507},
       [](Api&, R, Id) -> Response {
         bad_request("bad_stream", "the frame stream is empty (see proto/frame-stream.md)");
       }},
      {"POST", "/v1/scans/{id}/finish", {202, 404, 409},
       [](Api& a, R, Id id) { return a.finish(id); }},
      {"POST", "/v1/scans/{id}/retry", {202, 404, 409},
       [](Api& a, R, Id id) { return a.retry(Kind::Scan, id); }},
      {"POST", "/v1/scans/{id}/cancel", {200, 404, 409},
       [](Api& a, R, Id id) { return a.cancel(Kind::Scan, id); }},
      {"GET", "/v1/scans/{id}/mesh", {200, 404, 409},
       [](Api& a, R r, Id id) { return a.get_mesh(Kind::Scan, id, r); }},
      {"GET", "/v1/scans/{id}/trajectory", {200, 404, 409},
       [](Api& a, R, Id id) { return a.get_trajectory(id); }},
      {"GET", "/v1/scans/{id}/preview.png", {200, 304, 404, 409},
       [](Api& a, R r, Id id) { return a.get_preview(id, r); }},
      {"GET", "/v1/meshes", {200, 404}, [](Api& a, R r, Id) { return a.list(Kind::Mesh, r); }},
      {"POST", "/v1/meshes", {201, 507}, [](Api& a, R r, Id) { return a.create_mesh_job(r); }},
      {"GET", "/v1/meshes/{id}", {200, 404},
       [](Api& a, R r, Id id) { return a.get_record(Kind::Mesh, id, r); }},
      {"DELETE", "/v1/meshes/{id}", {204, 404},
       [](Api& a, R, Id id) { return a.remove(Kind::Mesh, id); }},
      {"GET", "/v1/meshes/{id}/mesh", {200, 404, 409},
       [](Api& a, R r, Id id) { return a.get_mesh(Kind::Mesh, id, r); }},
      {"POST", "/v1/meshes/{id}/retry", {202, 404, 409},
       [](Api& a, R, Id id) { return a.retry(Kind::Mesh, id); }},
      {"POST", "/v1/meshes/{id}/cancel", {200, 404, 409},
       [](Api& a, R, Id id) { return a.cancel(Kind::Mesh, id); }},
      {"GET", "/v1/devices", {200}, [](Api& a, R r, Id) { return a.devices(r); }},
      {"POST", "/v1/devices/kinect/scans", {201, 404, 409},
       [](Api& a, R r, Id) { return a.devices(r); }},
  };
  return t;
}

std::vector<RouteInfo> Api::routes() {
  std::vector<RouteInfo> out;
  for (const Route& r : table()) out.push_back({r.method, r.path, r.statuses});
  return out;
}

std::vector<int> Api::common_statuses() {
  return {400, 401, 403, 405, 408, 413, 415, 429, 431, 500, 503};
}

Response Api::route(const Request& r) {
  const auto p = split_path(r.path);
  const std::string& m = r.method;
  std::string allowed;  // methods of the templates the path matches
  for (const Route& route : table()) {
    const auto t = split_path(route.path);
    std::string id;
    bool match = true;
    for (std::size_t i = 0; i < t.size() && i < p.size() && match; ++i) {
      if (t[i] != "{id}") {
        match = t[i] == p[i];
        continue;
      }
      // Whatever follows, a path that reaches an id position holds an id there (400 otherwise:
      // "/v1/scans/../../etc/passwd" is a bad id, not an unknown route).
      check_id(p[i]);
      id = p[i];
    }
    if (!match || t.size() != p.size()) continue;
    // HEAD of the dashboard's files too (a GET without the body, as cpp-httplib sends it).
    if (route.method == m || (m == "HEAD" && t.empty())) return route.handle(*this, r, id);
    if (allowed.find(route.method) == std::string::npos)
      allowed += (allowed.empty() ? "" : ", ") + std::string(route.method);
  }
  if (!allowed.empty()) {
    Response e = error_response(405, "method_not_allowed",
                                m + " is not allowed on " + r.path + " (allowed: " + allowed + ")");
    e.headers.emplace_back("Allow", allowed);
    return e;
  }
  if ((m == "GET" || m == "HEAD") && (p.empty() || p[0] != "v1")) return get_static(r);
  throw ApiError(404, "not_found", "no route " + r.path);
}

Response Api::get_static(const Request& r) {
  if (!web_root_.empty())
    if (auto file = serve_static(web_root_, r.path)) return *file;
  throw ApiError(404, "not_found", "no route " + r.path);
}

Response Api::get_record(store::Kind kind, const std::string& id, const Request& r) {
  only_params(r, {});
  // The claim before the record: a claim seen released was released after its stream's last
  // commit, so the count read next is final.
  const bool is_streaming = kind == store::Kind::Scan && streaming(id);
  json j = record_json(store_.get(kind, id));
  if (kind == store::Kind::Scan) {
    j["streaming"] = is_streaming;
    daemon::LiveFusion* live = live_fusion();
    j["live"] = live ? live->status(id) : nullptr;
  }
  return json_response(200, j);
}

Response Api::devices(const Request& r) {
  const auto p = split_path(r.path);
  only_params(r, {});
  if (p.size() == 2)
    return json_response(200, live_ ? live_->devices() : json{{"devices", json::array()}});
  if (p.size() == 4 && p[2] == "kinect" && p[3] == "scans") {
    if (!live_) throw ApiError(404, "no_device", "no Kinect found: live scans are not enabled");
    json body = json::object();
    if (!r.body.empty()) {
      body = json::parse(r.body, nullptr, false);
      if (body.is_discarded()) bad_request("invalid_json", "body: not JSON");
    }
    try {
      store::Record rec = live_->start(body);
      return json_response(201, record_json(rec));
    } catch (const daemon::NoDevice& e) {
      throw ApiError(404, "no_device", e.what());
    } catch (const daemon::DeviceConflict& e) {
      throw ApiError(409, "device_busy", e.what());
    }
  }
  throw ApiError(404, "not_found", "no route " + r.path);
}

Response Api::healthz() {
  return json_response(200, {{"status", "ok"}});
}

Response Api::readyz() {
  if (!context_ && runs_jobs_)
    throw ApiError(503, "not_ready", "no Vulkan device: " + context_error_);
  if (auto why = store_.check_writable())
    throw ApiError(503, "not_ready", "the store is not writable: " + *why);
  nlohmann::json body = {{"status", "ready"}};
  if (context_) body["device"] = context_->info().name;
  const store::Recovery rec = store_.last_recovery();
  if (!rec.quarantine.empty())
    body["quarantine"] = {{"path", rec.quarantine},
                          {"directories", rec.quarantined_dirs},
                          {"files", rec.quarantined_files}};
  return json_response(200, body);
}

Response Api::metrics() {
  std::ostringstream o;
  o << metrics_.prometheus();
  o << "# HELP fusiond_jobs Records by kind and state.\n# TYPE fusiond_jobs gauge\n";
  for (auto kind : {store::Kind::Scan, store::Kind::Mesh})
    for (const auto& [state, n] : store_.count_by_state(kind))
      o << "fusiond_jobs{kind=\"" << store::kind_name(kind) << "\",state=\""
        << store::state_name(state) << "\"} " << n
        << "\n";
  o << "# HELP fusiond_bytes_stored Bytes under the data directory.\n"
       "# TYPE fusiond_bytes_stored gauge\n"
    << "fusiond_bytes_stored " << store_.bytes_stored() << "\n";
  const store::Recovery rec = store_.last_recovery();
  o << "# HELP fusiond_store_quarantined What start-up moved to the quarantine (no row).\n"
       "# TYPE fusiond_store_quarantined gauge\n"
    << "fusiond_store_quarantined{what=\"directories\"} " << rec.quarantined_dirs << "\n"
    << "fusiond_store_quarantined{what=\"files\"} " << rec.quarantined_files << "\n";
  o << "# HELP fusiond_store_checkpoints WAL checkpoints into fusiond.db since start.\n"
       "# TYPE fusiond_store_checkpoints counter\n"
    << "fusiond_store_checkpoints " << store_.checkpoints() << "\n";
  std::int64_t queued = 0, running = 0;
  for (auto kind : {store::Kind::Scan, store::Kind::Mesh}) {
    const auto counts = store_.count_by_state(kind);
    queued += counts.at(store::kQueued);
    running += counts.at(store::kRunning);
  }
  o << "# HELP fusiond_queue_depth Jobs waiting for a worker, over every node.\n"
       "# TYPE fusiond_queue_depth gauge\n"
    << "fusiond_queue_depth " << queued << "\n"
    << "# HELP fusiond_jobs_running Jobs running, over every node.\n"
       "# TYPE fusiond_jobs_running gauge\n"
    << "fusiond_jobs_running " << running << "\n"
    << "# HELP fusiond_lease_renewals_total Job leases this node renewed.\n"
       "# TYPE fusiond_lease_renewals_total counter\n"
    << "fusiond_lease_renewals_total " << store_.lease_renewals() << "\n"
    << "# HELP fusiond_leases_lost_total Job leases this node found taken over.\n"
       "# TYPE fusiond_leases_lost_total counter\n"
    << "fusiond_leases_lost_total " << store_.leases_lost() << "\n";
  o << "# HELP fusiond_workers_busy Jobs running now.\n# TYPE fusiond_workers_busy gauge\n"
    << "fusiond_workers_busy " << (workers_ ? workers_->busy() : 0) << "\n";
  if (daemon::LiveFusion* live = live_fusion())
    o << "# HELP fusiond_live_sessions Open scans being fused as they upload.\n"
         "# TYPE fusiond_live_sessions gauge\n"
      << "fusiond_live_sessions " << live->sessions() << "\n"
      << "# HELP fusiond_live_reserved_bytes GPU memory reserved by live fusion sessions.\n"
         "# TYPE fusiond_live_reserved_bytes gauge\n"
      << "fusiond_live_reserved_bytes " << live->reserved_bytes() << "\n";
  o << "# HELP fusiond_device_info The Vulkan device jobs run on.\n"
       "# TYPE fusiond_device_info gauge\n";
  if (context_)
    o << "fusiond_device_info{name=\"" << daemon::prometheus_label(context_->info().name)
      << "\",type=\"" << context_->info().type << "\",driver=\""
      << daemon::prometheus_label(context_->info().driver_name) << "\"} 1\n";
  else
    o << "fusiond_device_info{name=\"none\",type=\"none\",driver=\"none\"} 0\n";
  Response r;
  r.content_type = "text/plain; version=0.0.4; charset=utf-8";
  r.body = o.str();
  return r;
}

void Api::claim_stream(const std::string& id) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  if (!streaming_.insert(id).second)
    throw ApiError(409, "stream_active",
                   "scan " + id +
                       " is receiving another frame stream; retry once it has ended (GET shows "
                       "\"streaming\": false)");
}

void Api::release_stream(const std::string& id) noexcept {
  std::lock_guard<std::mutex> lock(streams_mu_);
  streaming_.erase(id);
}

bool Api::streaming(const std::string& id) const {
  std::lock_guard<std::mutex> lock(streams_mu_);
  return streaming_.count(id) > 0;
}

}  // namespace fusion::http