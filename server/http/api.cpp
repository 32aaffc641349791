#include "server/http/api.hpp"

#include <charconv>
#include <chrono>
#include <cmath>
#include <ctime>
#include <iostream>
#include <set>
#include <sstream>

#include "mesh/io.hpp"
#include "server/daemon/spec.hpp"
#include "server/http/static_files.hpp"
#include "server/ingest/image.hpp"
#include "server/store/files.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

Response json_response(int status, const json& body) {
  Response r;
  r.status = status;
  r.body = body.dump();
  r.body += '\n';
  return r;
}

[[noreturn]] void bad_request(const std::string& code, const std::string& message) {
  throw ApiError(400, code, message);
}

std::string iso8601(double seconds) {
  std::time_t t = static_cast<std::time_t>(seconds);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[96];
  int ms = static_cast<int>((seconds - std::floor(seconds)) * 1000);
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900,
                tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, ms);
  return buf;
}

json record_json(const store::Record& r) {
  json j = {{"id", r.id},
            {"name", r.name},
            {"state", r.state},
            {"progress", r.progress},
            {"stage", r.stage},
            {"attempts", r.attempts},
            {"created", iso8601(r.created)},
            {"updated", iso8601(r.updated)}};
  if (r.kind == store::Kind::Scan) {
    j["frames"] = r.frames;
    j["intrinsics"] = r.spec.at("intrinsics");
    j["depth_scale"] = r.spec.at("depth_scale");
    j["options"] = r.spec.value("options", json::object());
  } else {
    j["enhance"] = r.spec.value("enhance", json::object());
  }
  if (!r.error.empty()) j["error"] = r.error;
  if (!r.stats.is_null()) j["stats"] = r.stats;
  return j;
}

// The only query parameters a route takes; anything else is refused, so typos show.
void only_params(const Request& r, const std::set<std::string>& known) {
  for (const auto& [key, value] : r.query) {
    if (!known.count(key)) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      bad_request("unknown_parameter", "unknown query parameter '" + key + "'" +
                                           (list.empty() ? "" : " (known: " + list + ")"));
    }
    if (r.query.count(key) > 1) bad_request("invalid_parameter", key + ": given more than once");
  }
}

std::optional<std::string> param(const Request& r, const std::string& key) {
  auto it = r.query.find(key);
  if (it == r.query.end()) return std::nullopt;
  return it->second;
}

long long parse_int(const std::string& field, const std::string& text, long long lo, long long hi) {
  long long v = 0;
  auto [p, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || p != text.data() + text.size() || text.empty())
    bad_request("invalid_parameter", field + ": '" + text + "' is not an integer");
  if (v < lo || v > hi)
    bad_request("invalid_parameter", field + ": " + text + " is outside " + std::to_string(lo) +
                                         ".." + std::to_string(hi));
  return v;
}

double parse_number(const std::string& field, const std::string& text) {
  // strtod accepts a superset of JSON numbers; reject what is left over, and non-finite values.
  char* end = nullptr;
  double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(v))
    bad_request("invalid_field", field + ": '" + text + "' is not a finite number");
  return v;
}

// Sixteen numbers, row-major camera-to-world, as a JSON array or separated by commas/blanks.
proto::Pose parse_pose_text(const std::string& text) {
  std::vector<double> values;
  std::string t = text;
  if (!t.empty() && t.front() == '[') {
    json j = json::parse(t, nullptr, false);
    if (j.is_discarded() || !j.is_array())
      bad_request("invalid_field", "pose: not a JSON array of 16 numbers");
    for (const auto& v : j) {
      if (!v.is_number()) bad_request("invalid_field", "pose: not a JSON array of 16 numbers");
      values.push_back(v.get<double>());
    }
  } else {
    for (char& c : t)
      if (c == ',') c = ' ';
    std::istringstream in(t);
    std::string token;
    while (in >> token) values.push_back(parse_number("pose", token));
  }
  if (values.size() != 16)
    bad_request("invalid_field",
                "pose: " + std::to_string(values.size()) + " numbers, need 16 (row-major 4x4)");
  proto::Pose p{};
  for (int i = 0; i < 16; ++i) {
    if (!std::isfinite(values[i])) bad_request("invalid_field", "pose: not finite");
    p[i] = values[i];
  }
  if (std::abs(p[12]) > 1e-6 || std::abs(p[13]) > 1e-6 || std::abs(p[14]) > 1e-6 ||
      std::abs(p[15] - 1) > 1e-6)
    bad_request("invalid_field", "pose: the last row must be 0 0 0 1");
  // The rotation must be orthonormal (R R^T = I within 1e-3) with determinant +1.
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double d = 0;
      for (int k = 0; k < 3; ++k) d += p[a * 4 + k] * p[b * 4 + k];
      if (std::abs(d - (a == b ? 1.0 : 0.0)) > 1e-3)
        bad_request("invalid_field", "pose: the upper-left 3x3 is not a rotation");
    }
  const double det = p[0] * (p[5] * p[10] - p[6] * p[9]) - p[1] * (p[4] * p[10] - p[6] * p[8]) +
                     p[2] * (p[4] * p[9] - p[5] * p[8]);
  if (det < 0) bad_request("invalid_field", "pose: the rotation is a reflection");
  return p;
}

std::optional<mesh::Format> format_from_content_type(const std::string& content_type) {
  std::string t = content_type.substr(0, content_type.find(';'));
  while (!t.empty() && t.back() == ' ') t.pop_back();
  for (auto& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (t == "model/ply" || t == "application/ply" || t == "text/ply") return mesh::Format::Ply;
  if (t == "model/obj" || t == "text/obj") return mesh::Format::Obj;
  if (t == "model/off" || t == "application/off" || t == "text/off") return mesh::Format::Off;
  if (t == "model/stl" || t == "application/sla" || t == "application/vnd.ms-pki.stl")
    return mesh::Format::Stl;
  if (t == "model/gltf-binary") return mesh::Format::Glb;
  return std::nullopt;
}

std::string media_type(mesh::Format f) {
  switch (f) {
    case mesh::Format::Ply:
      return "model/ply";
    case mesh::Format::Obj:
      return "model/obj";
    case mesh::Format::Stl:
      return "model/stl";
    case mesh::Format::Glb:
      return "model/gltf-binary";
    case mesh::Format::Off:
      return "model/off";
  }
  return "application/octet-stream";
}

mesh::Format parse_format(const std::optional<std::string>& name) {
  if (!name) return mesh::Format::Ply;
  for (auto f : {mesh::Format::Ply, mesh::Format::Obj, mesh::Format::Off, mesh::Format::Stl,
                 mesh::Format::Glb})
    if (*name == mesh::format_name(f)) return f;
  bad_request("invalid_parameter", "format: '" + *name + "' is not ply, obj, off, stl or glb");
}

Response file_response(const fs::path& path, const std::string& content_type,
                       const std::string& download_name) {
  Response r;
  r.body = store::read_file(path);
  r.content_type = content_type;
  if (!download_name.empty())
    r.headers.emplace_back("Content-Disposition", "attachment; filename=\"" + download_name + "\"");
  return r;
}

// A record must be done before its outputs exist.
void require_done(const store::Record& r) {
  if (r.state != store::kDone) {
    std::string m = std::string(store::kind_name(r.kind)) + " " + r.id + " is " + r.state;
    m += r.state == store::kFailed ? " (" + r.error + "): it has no outputs"
                                   : "; its outputs exist once it is done";
    throw ApiError(409, "not_done", m);
  }
}

std::vector<std::string> split_path(const std::string& path) {
  std::vector<std::string> parts;
  std::string cur;
  for (char c : path) {
    if (c == '/') {
      if (!cur.empty()) parts.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) parts.push_back(cur);
  return parts;
}

void check_id(const std::string& id) {
  if (!store::valid_id(id))
    throw ApiError(400, "invalid_id", "'" + id + "' is not an id (32 lowercase hex digits)");
}

}  // namespace

proto::Pose parse_pose(const std::string& text) {
  return parse_pose_text(text);
}

std::string Request::header(const std::string& name) const {
  auto it = headers.find(name);
  return it == headers.end() ? "" : it->second;
}

Response error_response(int status, const std::string& code, const std::string& message) {
  return json_response(status, {{"error", {{"code", code}, {"message", message}}}});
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
  } catch (const ApiError& e) {
    r = error_response(e.status(), e.code(), e.what());
  } catch (const daemon::SpecError& e) {
    r = error_response(400, e.code(), e.what());
  } catch (const store::NotFound& e) {
    r = error_response(404, "not_found", e.what());
  } catch (const store::Conflict& e) {
    r = error_response(409, "conflict", e.what());
  } catch (const ingest::ImageSizeError& e) {
    r = error_response(400, "wrong_size", e.what());
  } catch (const ingest::ImageError& e) {
    r = error_response(400, "invalid_image", e.what());
  } catch (const mesh::FormatError& e) {
    r = error_response(400, "invalid_mesh", e.what());
  } catch (const json::exception& e) {
    r = error_response(400, "invalid_json", e.what());
  } catch (const std::invalid_argument& e) {
    r = error_response(400, "bad_request", e.what());
  } catch (const std::exception& e) {
    std::cerr << "fusiond: " << request.method << " " << request.path << ": " << e.what() << "\n";
    r = error_response(500, "internal", e.what());
  }
  metrics_.request(request.method, r.status);
  return r;
}

Response Api::route(const Request& r) {
  const auto p = split_path(r.path);
  const std::string& m = r.method;
  auto allow = [&](const std::string& methods) -> Response {
    Response e = error_response(405, "method_not_allowed",
                                m + " is not allowed on " + r.path + " (allowed: " + methods + ")");
    e.headers.emplace_back("Allow", methods);
    return e;
  };
  if (p.size() == 1 && (p[0] == "healthz" || p[0] == "readyz" || p[0] == "metrics")) {
    if (m != "GET") return allow("GET");
    only_params(r, {});
    return p[0] == "healthz" ? healthz() : p[0] == "readyz" ? readyz() : metrics();
  }
  if (p.size() >= 2 && p[0] == "v1" && (p[1] == "scans" || p[1] == "meshes")) {
    const store::Kind kind = p[1] == "scans" ? store::Kind::Scan : store::Kind::Mesh;
    if (p.size() == 2) {
      if (m == "GET") return list(kind, r);
      if (m == "POST") return kind == store::Kind::Scan ? create_scan(r) : create_mesh_job(r);
      return allow("GET, POST");
    }
    const std::string& id = p[2];
    check_id(id);
    if (p.size() == 3) {
      if (m == "GET") {
        only_params(r, {});
        // The claim before the record: a claim seen released was released after its stream's
        // last commit, so the count read next is final.
        const bool is_streaming = kind == store::Kind::Scan && streaming(id);
        json j = record_json(store_.get(kind, id));
        if (kind == store::Kind::Scan) j["streaming"] = is_streaming;
        return json_response(200, j);
      }
      if (m == "DELETE") return remove(kind, id);
      return allow("GET, DELETE");
    }
    if (p.size() == 4) {
      const std::string& leaf = p[3];
      if (leaf == "mesh") return m == "GET" ? get_mesh(kind, id, r) : allow("GET");
      if (kind == store::Kind::Scan) {
        if (leaf == "frames") return m == "POST" ? add_frame(id, r) : allow("POST");
        if (leaf == "finish") return m == "POST" ? finish(id) : allow("POST");
        if (leaf == "stream" && m == "POST")  // a non-empty body goes to stream.hpp instead
          bad_request("bad_stream", "the frame stream is empty (see proto/frame-stream.md)");
        if (leaf == "trajectory") return m == "GET" ? get_trajectory(id) : allow("GET");
        if (leaf == "preview.png") return m == "GET" ? get_preview(id, r) : allow("GET");
      }
      if (leaf == "cancel") return m == "POST" ? cancel(kind, id) : allow("POST");
    }
  }
  if (p.size() >= 2 && p[0] == "v1" && p[1] == "devices") return devices(r);
  if ((m == "GET" || m == "HEAD") && !web_root_.empty() && (p.empty() || p[0] != "v1"))
    if (auto file = serve_static(web_root_, r.path)) return *file;
  throw ApiError(404, "not_found", "no route " + r.path);
}

Response Api::create_scan(const Request& r) {
  only_params(r, {});
  const std::string type = r.header("content-type");
  if (type.rfind("application/json", 0) != 0)
    throw ApiError(415, "unsupported_media_type",
                   "POST /v1/scans takes application/json, not '" + type + "'");
  json body;
  try {
    body = json::parse(r.body);
  } catch (const json::parse_error& e) {
    bad_request("invalid_json", std::string("body: ") + e.what());
  }
  daemon::ScanSpec spec = daemon::parse_scan_spec(body);
  // Store the request as checked, with the name defaulted.
  store::Record rec = store_.create_scan(spec.name, body);
  return json_response(201, record_json(rec));
}

Response Api::list(store::Kind kind, const Request& r) {
  only_params(r, {"state", "limit", "after"});
  auto state = param(r, "state");
  if (state) {
    static const std::set<std::string> states = {store::kReceiving, store::kQueued,
                                                 store::kRunning,   store::kDone,
                                                 store::kFailed,    store::kCancelled};
    if (!states.count(*state))
      bad_request("invalid_parameter", "state: '" + *state + "' is not a state");
  }
  const int limit =
      static_cast<int>(param(r, "limit") ? parse_int("limit", *param(r, "limit"), 1, 1000) : 100);
  auto after = param(r, "after");
  if (after) check_id(*after);
  auto records = store_.list(kind, state, limit, after);
  json items = json::array();
  for (const auto& rec : records) items.push_back(record_json(rec));
  json body = {{kind == store::Kind::Scan ? "scans" : "meshes", items}};
  body["next"] = static_cast<int>(records.size()) == limit ? json(records.back().id) : json();
  return json_response(200, body);
}

Response Api::add_frame(const std::string& id, const Request& r) {
  only_params(r, {});
  store::Record rec = store_.get(store::Kind::Scan, id);
  if (rec.state != store::kReceiving)
    throw store::Conflict("scan " + id + " is " + rec.state + ", not receiving frames");
  if (!r.multipart)
    throw ApiError(415, "unsupported_media_type",
                   "frames are multipart/form-data with a 'depth' part, not '" +
                       r.header("content-type") + "'");
  const daemon::ScanSpec spec = daemon::parse_scan_spec(rec.spec);
  const Part *depth = nullptr, *color = nullptr, *timestamp = nullptr, *pose = nullptr;
  for (const Part& part : r.parts) {
    const Part** slot = part.name == "depth"       ? &depth
                        : part.name == "color"     ? &color
                        : part.name == "timestamp" ? &timestamp
                        : part.name == "pose"      ? &pose
                                                   : nullptr;
    if (!slot)
      bad_request("unknown_field",
                  "unknown form field '" + part.name + "' (known: depth, color, timestamp, pose)");
    if (*slot) bad_request("invalid_field", part.name + ": given more than once");
    *slot = &part;
  }
  if (!depth) bad_request("invalid_field", "depth: required (a 16-bit PNG)");
  const auto& k = spec.intrinsics;
  // Another size than the scan's is refused from the header, before decoding (wrong_size).
  ingest::read_png16(depth->content, "depth", ingest::ImageSize{k.width, k.height});
  std::string color_ext;
  if (color) {
    ingest::read_color(color->content, "color", ingest::ImageSize{k.width, k.height});
    color_ext = color->content.rfind("\x89PNG", 0) == 0 ? "png" : "jpg";
  }
  double t =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  if (timestamp) t = parse_number("timestamp", timestamp->content);
  std::optional<proto::Pose> T;
  if (pose) T = parse_pose_text(pose->content);
  if (!T && spec.reconstruct.poses == pipeline::ReconstructOptions::Poses::Given)
    bad_request("invalid_field", "pose: required, the scan was created with poses \"given\"");
  const std::int64_t n =
      store_.add_frame(id, depth->content, color ? color->content : "", color_ext, t, T);
  metrics_.frame(depth->content.size() + (color ? color->content.size() : 0));
  return json_response(202, {{"id", id}, {"frames", n}});
}

Response Api::finish(const std::string& id) {
  store::Record rec = store_.finish(id);
  if (workers_) workers_->notify();
  return json_response(202, record_json(rec));
}

Response Api::cancel(store::Kind kind, const std::string& id) {
  return json_response(200, record_json(store_.cancel(kind, id)));
}

Response Api::remove(store::Kind kind, const std::string& id) {
  store_.remove(kind, id);
  Response r;
  r.status = 204;
  r.content_type.clear();
  return r;
}

Response Api::get_mesh(store::Kind kind, const std::string& id, const Request& r) {
  store::Record rec = store_.get(kind, id);
  const fs::path out = store_.output_dir(kind, id);
  fs::path file;
  if (kind == store::Kind::Scan) {
    only_params(r, {"format", "variant"});
    auto variant = param(r, "variant");
    if (variant && *variant != "raw" && *variant != "enhanced")
      bad_request("invalid_parameter", "variant: '" + *variant + "' is not raw or enhanced");
    const mesh::Format f = parse_format(param(r, "format"));
    require_done(rec);
    std::error_code ec;
    const bool has_enhanced = fs::exists(out / daemon::kEnhancedMesh, ec);
    if (variant && *variant == "enhanced" && !has_enhanced)
      throw ApiError(404, "not_found",
                     "scan " + id +
                         " has no enhanced mesh: it was created without "
                         "options.enhance");
    const bool enhanced = variant ? *variant == "enhanced" : has_enhanced;
    file = out / (enhanced ? daemon::kEnhancedMesh : daemon::kRawMesh);
    const std::string base = (rec.name.empty() ? id : rec.name) + (enhanced ? "" : "-raw");
    if (f == mesh::Format::Ply) return file_response(file, media_type(f), base + ".ply");
    Response resp;
    resp.body = mesh::write_mesh(
        mesh::read_mesh(store::read_file(file), mesh::Format::Ply, file.string()).mesh, f);
    resp.content_type = media_type(f);
    resp.headers.emplace_back("Content-Disposition",
                              "attachment; filename=\"" + base + "." + mesh::format_name(f) + "\"");
    return resp;
  }
  only_params(r, {"format"});
  const mesh::Format f = parse_format(param(r, "format"));
  require_done(rec);
  file = out / daemon::kMeshOutput;
  const std::string base = rec.name.empty() ? id : rec.name;
  if (f == mesh::Format::Ply) return file_response(file, media_type(f), base + ".ply");
  Response resp;
  resp.body = mesh::write_mesh(
      mesh::read_mesh(store::read_file(file), mesh::Format::Ply, file.string()).mesh, f);
  resp.content_type = media_type(f);
  return resp;
}

Response Api::get_trajectory(const std::string& id) {
  store::Record rec = store_.get(store::Kind::Scan, id);
  require_done(rec);
  return file_response(store_.output_dir(store::Kind::Scan, id) / daemon::kTrajectory,
                       "text/plain; charset=utf-8", "");
}

Response Api::get_preview(const std::string& id, const Request& r) {
  only_params(r, {"kind"});
  auto which = param(r, "kind");
  if (which && *which != "normals" && *which != "color")
    bad_request("invalid_parameter", "kind: '" + *which + "' is not normals or color");
  store::Record rec = store_.get(store::Kind::Scan, id);
  require_done(rec);
  const bool color = which && *which == "color";
  return file_response(
      store_.output_dir(store::Kind::Scan, id) / (color ? daemon::kPreviewColor : daemon::kPreview),
      "image/png", "");
}

Response Api::create_mesh_job(const Request& r) {
  only_params(r, {"name", "subdivide", "omega", "smooth", "iterations", "equalize"});
  json enhance = json::object();
  for (const char* key : {"subdivide", "iterations"})
    if (auto v = param(r, key)) enhance[key] = parse_int(key, *v, -1000000, 1000000);
  if (auto v = param(r, "omega")) enhance["omega"] = parse_number("omega", *v);
  for (const char* key : {"smooth", "equalize"})
    if (auto v = param(r, key)) enhance[key] = *v;
  pipeline::EnhanceOptions options = daemon::parse_enhance(enhance, "");
  try {
    pipeline::validate(options);
  } catch (const std::invalid_argument& e) {
    bad_request("invalid_parameter", e.what());
  }
  if (!pipeline::any_stage(options))
    bad_request("invalid_parameter",
                "no stage asked for: give subdivide, smooth or equalize (e.g. ?subdivide=1)");
  if (r.multipart)
    throw ApiError(415, "unsupported_media_type",
                   "send the mesh file as the body, not as multipart/form-data");
  if (r.body.empty()) bad_request("invalid_mesh", "the body is empty; send a PLY, OFF, OBJ or STL");
  std::optional<mesh::Format> format = format_from_content_type(r.header("content-type"));
  if (!format) format = mesh::sniff_format(std::string_view(r.body).substr(0, 4096));
  if (!format)
    throw ApiError(415, "unsupported_media_type",
                   "the body is not a PLY, OFF, OBJ or STL mesh (by Content-Type or content)");
  if (*format == mesh::Format::Glb)
    throw ApiError(415, "unsupported_media_type", "GLB is an output format only");
  // Read it now, so a broken mesh is the client's 400 and not a failed job.
  mesh::ReadResult read = mesh::read_mesh(r.body, *format, "body");
  if (read.mesh.faces.empty()) bad_request("invalid_mesh", "body: the mesh has no faces");
  const std::string name = param(r, "name").value_or("");
  if (name.size() > 200) bad_request("invalid_parameter", "name: longer than 200 characters");
  json spec = {{"enhance", daemon::enhance_json(options)}, {"format", mesh::format_name(*format)}};
  store::Record rec = store_.create_mesh_job(name, spec, r.body, mesh::format_name(*format));
  if (workers_) workers_->notify();
  return json_response(201, record_json(rec));
}

Response Api::devices(const Request& r) {
  const auto p = split_path(r.path);
  only_params(r, {});
  if (p.size() == 2) {
    if (r.method != "GET") throw ApiError(405, "method_not_allowed", "GET only on " + r.path);
    return json_response(200, live_ ? live_->devices() : json{{"devices", json::array()}});
  }
  if (p.size() == 4 && p[2] == "kinect" && p[3] == "scans") {
    if (r.method != "POST") throw ApiError(405, "method_not_allowed", "POST only on " + r.path);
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
  if (!context_) throw ApiError(503, "not_ready", "no Vulkan device: " + context_error_);
  if (auto why = store_.check_writable())
    throw ApiError(503, "not_ready", "the store is not writable: " + *why);
  return json_response(200, {{"status", "ready"}, {"device", context_->info().name}});
}

Response Api::metrics() {
  std::ostringstream o;
  o << metrics_.prometheus();
  o << "# HELP fusiond_jobs Records by kind and state.\n# TYPE fusiond_jobs gauge\n";
  for (auto kind : {store::Kind::Scan, store::Kind::Mesh})
    for (const auto& [state, n] : store_.count_by_state(kind))
      o << "fusiond_jobs{kind=\"" << store::kind_name(kind) << "\",state=\"" << state << "\"} " << n
        << "\n";
  o << "# HELP fusiond_bytes_stored Bytes under the data directory.\n"
       "# TYPE fusiond_bytes_stored gauge\n"
    << "fusiond_bytes_stored " << store_.bytes_stored() << "\n";
  o << "# HELP fusiond_workers_busy Jobs running now.\n# TYPE fusiond_workers_busy gauge\n"
    << "fusiond_workers_busy " << (workers_ ? workers_->busy() : 0) << "\n";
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
