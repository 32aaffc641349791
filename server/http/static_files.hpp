#pragma once
// The dashboard's static files (server/web): GET / is index.html, /vendor/... is the npm
// packages installed into server/web/node_modules at setup (three.js), anything else a file
// directly under the web root. Paths are checked segment by segment (no "..", ".", hidden
// names, backslashes or NULs) and the resolved file must lie inside its root, so a request can
// never reach beyond it, symlinks included.

#include <filesystem>
#include <optional>
#include <string>

namespace fusion::http {

struct Response;

/// The Content-Type for a file name by its extension (text types with charset=utf-8);
/// application/octet-stream when unknown.
std::string static_content_type(const std::string& filename);

/// The response for `path` (percent-decoded, without the query) under `web_root`, or nullopt
/// when no such file exists or the path is not a safe one (the caller answers 404).
std::optional<Response> serve_static(const std::filesystem::path& web_root,
                                     const std::string& path);

}  // namespace fusion::http
