#include <chrono>

#include "server/daemon/spec.hpp"
#include "server/http/api.hpp"
#include "server/http/api_util.hpp"
#include "server/http/errors.hpp"
#include "server/ingest/image.hpp"

// The scan and mesh-job routes of Api (routing is in api.cpp).
namespace fusion::http {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace detail;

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
  auto state_param = param(r, "state");
  std::optional<store::State> state;
  if (state_param) {
    state = store::parse_state(*state_param);
    if (!state) bad_request("invalid_parameter", "state: '" + *state_param + "' is not a state");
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
    throw store::Conflict("scan " + id + " is " + store::state_name(rec.state) +
                          ", not receiving frames");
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

Response Api::retry(store::Kind kind, const std::string& id) {
  store::Record rec = store_.retry(kind, id);
  if (workers_) workers_->notify();
  return json_response(202, record_json(rec));
}

Response Api::cancel(store::Kind kind, const std::string& id) {
  Response resp = json_response(200, record_json(store_.cancel(kind, id)));
  if (daemon::LiveFusion* live = live_fusion(); live && kind == store::Kind::Scan)
    live->forget(id);  // its GPU memory now, not at the next poll
  return resp;
}

Response Api::remove(store::Kind kind, const std::string& id) {
  store_.remove(kind, id);
  if (daemon::LiveFusion* live = live_fusion(); live && kind == store::Kind::Scan)
    live->forget(id);
  Response r;
  r.status = 204;
  r.content_type.clear();
  return r;
}

namespace {

// A mesh the store holds, for converting: it is ours, so one that does not read back is a server
// fault (500, not the client's 400 invalid_mesh), named without the server's directories.
mesh::Arrays stored_mesh(const std::string& ply, const std::string& name) {
  try {
    return mesh::read_mesh(ply, mesh::Format::Ply, name).mesh;
  } catch (const mesh::FormatError& e) {
    throw std::runtime_error(std::string("the stored mesh does not read back: ") + e.what());
  }
}

}  // namespace

Response Api::get_mesh(store::Kind kind, const std::string& id, const Request& r) {
  store::Record rec = store_.get(kind, id);
  std::string file;
  if (kind == store::Kind::Scan) {
    only_params(r, {"format", "variant"});
    auto variant = param(r, "variant");
    if (variant && *variant != "raw" && *variant != "enhanced")
      bad_request("invalid_parameter", "variant: '" + *variant + "' is not raw or enhanced");
    const mesh::Format f = parse_format(param(r, "format"));
    require_done(rec);
    const bool has_enhanced = store_.has_output(kind, id, daemon::kEnhancedMesh);
    if (variant && *variant == "enhanced" && !has_enhanced)
      throw ApiError(404, "not_found",
                     "scan " + id +
                         " has no enhanced mesh: it was created without "
                         "options.enhance");
    const bool enhanced = variant ? *variant == "enhanced" : has_enhanced;
    file = enhanced ? daemon::kEnhancedMesh : daemon::kRawMesh;
    const std::string base = (rec.name.empty() ? id : rec.name) + (enhanced ? "" : "-raw");
    if (f == mesh::Format::Ply)
      return blob_response(store_.open_output(kind, id, file), media_type(f), base + ".ply");
    // Converting reads the whole mesh anyway.
    const std::string ply = store_.read_output(kind, id, file);
    Response resp;
    resp.body = mesh::write_mesh(stored_mesh(ply, file), f);
    resp.content_type = media_type(f);
    resp.headers.emplace_back("Content-Disposition",
                              "attachment; filename=\"" + base + "." + mesh::format_name(f) + "\"");
    return resp;
  }
  only_params(r, {"format"});
  const mesh::Format f = parse_format(param(r, "format"));
  require_done(rec);
  file = daemon::kMeshOutput;
  const std::string base = rec.name.empty() ? id : rec.name;
  if (f == mesh::Format::Ply)
    return blob_response(store_.open_output(kind, id, file), media_type(f), base + ".ply");
  const std::string ply = store_.read_output(kind, id, file);
  Response resp;
  resp.body = mesh::write_mesh(stored_mesh(ply, file), f);
  resp.content_type = media_type(f);
  return resp;
}

Response Api::get_trajectory(const std::string& id) {
  store::Record rec = store_.get(store::Kind::Scan, id);
  if (rec.state != store::kDone)
    if (daemon::LiveFusion* live = live_fusion())
      if (auto text = live->trajectory(id)) {
        Response resp;
        resp.content_type = "text/plain; charset=utf-8";
        resp.body = std::move(*text);
        resp.headers.emplace_back("Cache-Control", "no-cache");
        return resp;
      }
  require_done(rec);
  return blob_response(store_.open_output(store::Kind::Scan, id, daemon::kTrajectory),
                       "text/plain; charset=utf-8", "");
}

Response Api::get_preview(const std::string& id, const Request& r) {
  only_params(r, {"kind"});
  auto which = param(r, "kind");
  if (which && *which != "normals" && *which != "color")
    bad_request("invalid_parameter", "kind: '" + *which + "' is not normals or color");
  store::Record rec = store_.get(store::Kind::Scan, id);
  const bool color = which && *which == "color";
  // While the scan is open (or its job runs), the live preview; once done, the job's.
  std::optional<daemon::LivePreview> image;
  if (rec.state != store::kDone)
    if (daemon::LiveFusion* live = live_fusion())
      image = live->preview(id, color);
  if (!image) {
    if (rec.state == store::kReceiving || rec.state == store::kQueued ||
        rec.state == store::kRunning)
      throw ApiError(409, "not_done",
                     "scan " + id + " is " + store::state_name(rec.state) +
                         " and has no live preview yet (it shows once a frame is fused)");
    require_done(rec);
    image = daemon::LivePreview{
        store_.read_output(store::Kind::Scan, id, color ? daemon::kPreviewColor : daemon::kPreview),
        {}};
    image->etag = daemon::entity_tag(image->png);
  }
  Response resp;
  resp.headers.emplace_back("ETag", image->etag);
  resp.headers.emplace_back("Cache-Control", "no-cache");
  if (etag_matches(r.header("if-none-match"), image->etag)) {
    resp.status = 304;
    resp.content_type.clear();
    return resp;
  }
  resp.content_type = "image/png";
  resp.body = std::move(image->png);
  return resp;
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
  if (!valid_utf8(name)) bad_request("invalid_parameter", "name: not valid UTF-8");
  json spec = {{"enhance", daemon::enhance_json(options)}, {"format", mesh::format_name(*format)}};
  store::Record rec = store_.create_mesh_job(name, spec, r.body, mesh::format_name(*format));
  if (workers_) workers_->notify();
  return json_response(201, record_json(rec));
}

}  // namespace fusion::http
