#pragma once
// The API's one error contract: which exception becomes which HTTP status and error code, used
// by every place that answers a request (Api::handle, the frame-stream route, the socket layer's
// exception handler), so that the same fault gets the same answer on every route. Error bodies
// are {"error": {"code": "...", "message": "..."}}; messages may echo client input, so they are
// serialised with invalid UTF-8 replaced (U+FFFD), never thrown over.

#include <exception>
#include <string>

#include <nlohmann/json.hpp>

namespace fusion::http {

struct Response;

/// An exception's HTTP status (4xx: the client's input, 5xx: ours) and machine-readable code.
struct ErrorKind {
  int status;
  std::string code;
};

/// The mapping: ApiError keeps its own status; SpecError 400 with its code; store::NotFound 404;
/// store::Conflict 409; image errors 400 wrong_size / invalid_image; mesh::FormatError 400
/// invalid_mesh; nlohmann::json errors (reading a client's JSON) 400 invalid_json; daemon::NoDevice
/// 404 no_device; DeviceConflict 409 device_busy; store::StorageFull 507 insufficient_storage; std::invalid_argument 400 bad_request; anything
/// else 500 internal.
ErrorKind classify(const std::exception& e);

/// The JSON error response for the exception in flight at `ep` (null or a non-std exception:
/// 500 internal). 5xx errors are logged to stderr with `context` (e.g. "POST /v1/scans").
Response error_from(const std::exception_ptr& ep, const std::string& context = "");

/// JSON text of `j` with invalid UTF-8 in its strings replaced by U+FFFD (never throws for it).
std::string safe_dump(const nlohmann::json& j);

/// Whether `text` is valid UTF-8.
bool valid_utf8(const std::string& text);

/// `text` with every absolute path of two or more components (a word starting with '/') cut to
/// its last component: what 5xx messages and job errors show clients, which must not learn the
/// server's directory layout ("/srv/fusiond/scans/ab/x.png: write: ..." -> "x.png: write: ...").
std::string hide_paths(const std::string& text);

/// `text` cut to at most `max` bytes (with "..." when cut) for echoing client input in messages.
std::string clip(const std::string& text, std::size_t max = 200);

}  // namespace fusion::http
