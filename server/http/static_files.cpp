#include "server/http/static_files.hpp"

#include <algorithm>
#include <cctype>
#include <map>

#include "server/http/api.hpp"
#include "server/store/files.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;

bool safe_segment(const std::string& s) {
  if (s.empty() || s.front() == '.') return false;  // "..", "." and hidden files
  return std::none_of(s.begin(), s.end(), [](char c) {
    return c == '\\' || c == '\0' || static_cast<unsigned char>(c) < 0x20;
  });
}

// Whether `inner` (canonical) lies inside `root` (canonical).
bool inside(const fs::path& root, const fs::path& inner) {
  auto r = root.begin(), i = inner.begin();
  for (; r != root.end(); ++r, ++i)
    if (i == inner.end() || *r != *i) return false;
  return true;
}

}  // namespace

std::string static_content_type(const std::string& filename) {
  static const std::map<std::string, std::string> types = {
      {".html", "text/html; charset=utf-8"},
      {".js", "text/javascript; charset=utf-8"},
      {".mjs", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},
      {".json", "application/json"},
      {".map", "application/json"},
      {".svg", "image/svg+xml"},
      {".png", "image/png"},
      {".jpg", "image/jpeg"},
      {".ico", "image/x-icon"},
      {".wasm", "application/wasm"},
      {".txt", "text/plain; charset=utf-8"},
      {".glb", "model/gltf-binary"},
  };
  std::string ext = fs::path(filename).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  auto it = types.find(ext);
  return it == types.end() ? "application/octet-stream" : it->second;
}

std::optional<Response> serve_static(const fs::path& web_root, const std::string& path) {
  if (path.size() > 1 && path.back() == '/') return std::nullopt;  // no directory listings
  std::vector<std::string> parts;
  std::string cur;
  for (char c : path + "/") {
    if (c != '/') {
      cur += c;
      continue;
    }
    if (!cur.empty()) {
      if (!safe_segment(cur)) return std::nullopt;
      parts.push_back(cur);
    }
    cur.clear();
  }
  fs::path root = web_root;
  std::size_t first = 0;
  if (parts.empty()) {
    parts.push_back("index.html");
  } else if (parts[0] == "vendor") {
    // The dashboard's runtime packages only (three.js); the test tools beside them are not
    // served.
    if (parts.size() < 2 || parts[1] != "three") return std::nullopt;
    root = web_root / "node_modules";
    first = 1;
  } else if (parts[0] == "node_modules" || parts[0] == "package.json" ||
             parts[0] == "package-lock.json") {
    return std::nullopt;  // setup's files, not the dashboard's
  }
  if (first >= parts.size()) return std::nullopt;
  fs::path file = root;
  for (std::size_t i = first; i < parts.size(); ++i) file /= parts[i];
  std::error_code ec;
  const fs::path real_root = fs::canonical(root, ec);
  if (ec) return std::nullopt;
  const fs::path real_file = fs::canonical(file, ec);
  if (ec || !inside(real_root, real_file) || !fs::is_regular_file(real_file, ec))
    return std::nullopt;
  Response r;
  r.body = store::read_file(real_file);
  r.content_type = static_content_type(real_file.filename().string());
  r.headers.emplace_back("X-Content-Type-Options", "nosniff");
  r.headers.emplace_back("Cache-Control", "no-cache");
  return r;
}

}  // namespace fusion::http
