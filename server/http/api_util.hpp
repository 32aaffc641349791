#pragma once
// Helpers shared by the API's route groups (api.cpp: routing, health and metrics;
// api_records.cpp: scans and mesh jobs): JSON answers, query parameters, ids, poses, formats.
// Internal to server/http.

#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mesh/io.hpp"
#include "server/http/api.hpp"
#include "server/http/request_parse.hpp"

namespace fusion::http::detail {

/// `body` as a JSON answer (invalid UTF-8 in its strings replaced, never thrown over).
Response json_response(int status, const nlohmann::json& body);
nlohmann::json record_json(const store::Record& r);
/// Refuses query parameters outside `known` (400 unknown_parameter) and repeated ones.
void only_params(const Request& r, const std::set<std::string>& known);
std::optional<std::string> param(const Request& r, const std::string& key);
std::optional<mesh::Format> format_from_content_type(const std::string& content_type);
std::string media_type(mesh::Format f);
mesh::Format parse_format(const std::optional<std::string>& name);
/// A stored blob streamed as the answer (Content-Length its size), as an attachment named
/// `download_name` unless that is empty.
Response blob_response(store::BlobReader blob, const std::string& content_type,
                       const std::string& download_name);
/// Whether an If-None-Match header's value names `etag` (or is "*").
bool etag_matches(const std::string& if_none_match, const std::string& etag);
/// 409 not_done unless the record is done.
void require_done(const store::Record& r);
std::vector<std::string> split_path(const std::string& path);
/// 400 invalid_id unless `id` is 32 lowercase hex digits.
void check_id(const std::string& id);

}  // namespace fusion::http::detail
