#pragma once
// fusiond's HTTP/JSON API as plain functions from a request to a response: no sockets, so the
// tests call them directly, and server.hpp only translates cpp-httplib's types. Every failure
// becomes {"error": {"code": "...", "message": "..."}} with a 4xx when the client is at fault
// (bad JSON, unknown fields, corrupt or mis-sized images, unknown ids, wrong state) and a 5xx
// when we are. See proto/openapi.yaml for the contract.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <istream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "gpu/vk/context.hpp"
#include "server/daemon/jobs.hpp"
#include "server/daemon/live_scans.hpp"
#include "server/daemon/metrics.hpp"
#include "server/store/store.hpp"

namespace fusion::http {

/// One part of a multipart/form-data body.
struct Part {
  std::string name, filename, content_type, content;
};

struct Request {
  std::string method;  // "GET", "POST", ...
  std::string path;    // percent-decoded, without the query
  std::multimap<std::string, std::string> query;
  std::map<std::string, std::string> headers;  // names in lower case
  std::string body;                            // empty for multipart requests
  bool multipart = false;
  std::vector<Part> parts;

  /// A header's value ("" when absent); `name` in lower case.
  std::string header(const std::string& name) const;
};

struct Response {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
  /// Instead of `body`: `stream_size` bytes read from `stream` as they are sent (a stored
  /// blob's download), so that no blob is ever held whole; a Range request is served from it.
  std::shared_ptr<std::istream> stream;
  std::uint64_t stream_size = 0;
};

/// One piece of `in` from `offset` (at most `length` bytes, 64 KiB at a time) handed to
/// `write`: the content provider of a streamed Response. False when `in` fails or ends early
/// (the download is cut, never padded) or `write` refuses.
bool send_piece(std::istream& in, std::uint64_t offset, std::uint64_t length,
                const std::function<bool(const char*, std::size_t)>& write);

/// A failure with its HTTP status and machine-readable code.
class ApiError : public std::runtime_error {
 public:
  ApiError(int status, std::string code, const std::string& message)
      : std::runtime_error(message), status_(status), code_(std::move(code)) {}
  int status() const { return status_; }
  const std::string& code() const { return code_; }

 private:
  int status_;
  std::string code_;
};

/// {"error": {"code", "message"}} with that status.
Response error_response(int status, const std::string& code, const std::string& message);

/// A checked pose: 16 numbers, row-major camera-to-world (a JSON array or blank/comma
/// separated), a rigid transform; ApiError 400 naming what is wrong otherwise.
proto::Pose parse_pose(const std::string& text);

/// One route the API serves: the method and the path template as proto/openapi.yaml writes
/// them ("/v1/scans/{id}/mesh"), and the statuses its handler answers besides the ones any
/// route may answer (Api::common_statuses()).
struct RouteInfo {
  std::string method, path;
  std::vector<int> statuses;
};

class Api {
 public:
  /// The routes handle() dispatches to: the table it matches requests against.
  static std::vector<RouteInfo> routes();
  /// What any route may answer (the HTTP layer's refusals, bad ids and parameters, faults):
  /// 400, 401, 403, 405, 408, 413, 415, 429, 431, 500, 503.
  static std::vector<int> common_statuses();

  /// `workers` (may be null in tests) is woken when a job is queued; `context` is null when no
  /// Vulkan device could be opened, `context_error` then says why (for /readyz).
  Api(store::Store& store, daemon::Workers* workers, daemon::Metrics& metrics,
      std::shared_ptr<gpu::Context> context, std::string context_error);

  /// Routes and answers one request. Never throws: exceptions become JSON errors.
  Response handle(const Request& request);
  /// Serves the dashboard's static files from `root` (server/web) for GETs outside /v1/;
  /// empty (the default): no dashboard.
  void set_web_root(std::filesystem::path root) { web_root_ = std::move(root); }
  /// Serves /v1/devices and live Kinect scans through `live` (null: no devices).
  void set_live_scans(daemon::LiveScans* live) { live_ = live; }
  /// Whether this process runs jobs (--role all or worker): only then does /readyz need a
  /// Vulkan device; an api node is ready with the store alone.
  void set_runs_jobs(bool runs_jobs) { runs_jobs_ = runs_jobs; }

  /// What the stream route (stream.hpp), which bypasses handle(), works on.
  store::Store& store() { return store_; }
  daemon::Metrics& counters() { return metrics_; }

  /// One frame stream per scan at a time, so that a client resuming after a broken connection
  /// cannot race the old request's last commit: claim_stream() throws ApiError 409
  /// stream_active while another request holds scan `id`; release_stream() ends the claim.
  /// GET /v1/scans/{id} reports a held claim as "streaming": true.
  void claim_stream(const std::string& id);
  void release_stream(const std::string& id) noexcept;
  bool streaming(const std::string& id) const;

 private:
  struct Route;
  static const std::vector<Route>& table();
  Response route(const Request& request);
  Response get_record(store::Kind kind, const std::string& id, const Request& r);
  /// The dashboard's files (404 without a web root or such a file).
  Response get_static(const Request& r);
  /// The workers' live fusion of open scans; null without workers, a GPU or live fusion.
  daemon::LiveFusion* live_fusion() const { return workers_ ? workers_->live() : nullptr; }
  Response create_scan(const Request& r);
  Response list(store::Kind kind, const Request& r);
  Response add_frame(const std::string& id, const Request& r);
  Response finish(const std::string& id);
  Response retry(store::Kind kind, const std::string& id);
  Response cancel(store::Kind kind, const std::string& id);
  Response get_mesh(store::Kind kind, const std::string& id, const Request& r);
  Response get_trajectory(const std::string& id);
  Response get_preview(const std::string& id, const Request& r);
  Response remove(store::Kind kind, const std::string& id);
  Response create_mesh_job(const Request& r);
  Response healthz();
  Response readyz();
  Response metrics();

  store::Store& store_;
  daemon::Workers* workers_;
  daemon::Metrics& metrics_;
  std::shared_ptr<gpu::Context> context_;
  std::string context_error_;
  std::filesystem::path web_root_;
  daemon::LiveScans* live_ = nullptr;
  bool runs_jobs_ = true;
  mutable std::mutex streams_mu_;
  std::set<std::string> streaming_;  // scans with a stream being read
  Response devices(const Request& r);
};

}  // namespace fusion::http
