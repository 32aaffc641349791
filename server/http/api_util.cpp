#include "server/http/api_util.hpp"

#include <cmath>
#include <ctime>

#include "server/http/errors.hpp"
#include "server/store/files.hpp"

namespace fusion::http::detail {
namespace {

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

}  // namespace

namespace fs = std::filesystem;
using nlohmann::json;

Response json_response(int status, const json& body) {
  Response r;
  r.status = status;
  r.body = safe_dump(body);
  r.body += '\n';
  return r;
}

json record_json(const store::Record& r) {
  json j = {{"id", r.id},
            {"name", r.name},
            {"state", store::state_name(r.state)},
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
  if (!r.error.empty()) j["error"] = hide_paths(r.error);  // a job's error names stored files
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

Response blob_response(store::BlobReader blob, const std::string& content_type,
                       const std::string& download_name) {
  Response r;
  r.stream = std::move(blob.stream);
  r.stream_size = blob.size;
  r.content_type = content_type;
  if (!download_name.empty())
    r.headers.emplace_back("Content-Disposition", "attachment; filename=\"" + download_name + "\"");
  return r;
}

bool etag_matches(const std::string& if_none_match, const std::string& etag) {
  // "*", or a comma-separated list of tags, weak ones (W/"...") compared weakly (RFC 9110 13.1.2).
  std::size_t at = 0;
  while (at < if_none_match.size()) {
    std::size_t end = if_none_match.find(',', at);
    if (end == std::string::npos) end = if_none_match.size();
    std::string tag = if_none_match.substr(at, end - at);
    const auto first = tag.find_first_not_of(" \t");
    const auto last = tag.find_last_not_of(" \t");
    tag = first == std::string::npos ? "" : tag.substr(first, last - first + 1);
    if (tag.rfind("W/", 0) == 0) tag.erase(0, 2);
    if (tag == "*" || tag == etag) return true;
    at = end + 1;
  }
  return false;
}

// A record must be done before its outputs exist.
void require_done(const store::Record& r) {
  if (r.state != store::kDone) {
    std::string m =
        std::string(store::kind_name(r.kind)) + " " + r.id + " is " + store::state_name(r.state);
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

}  // namespace fusion::http::detail
