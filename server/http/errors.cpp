#include "server/http/errors.hpp"

#include <iostream>

#include "mesh/io.hpp"
#include "server/daemon/live_scans.hpp"
#include "server/daemon/spec.hpp"
#include "server/http/api.hpp"
#include "server/ingest/image.hpp"
#include "server/store/store.hpp"

namespace fusion::http {

ErrorKind classify(const std::exception& e) {
  // Most derived first: SpecError is an invalid_argument, ImageSizeError an ImageError.
  if (auto* a = dynamic_cast<const ApiError*>(&e)) return {a->status(), a->code()};
  if (auto* s = dynamic_cast<const daemon::SpecError*>(&e)) return {400, s->code()};
  if (dynamic_cast<const store::NotFound*>(&e)) return {404, "not_found"};
  if (dynamic_cast<const store::Conflict*>(&e)) return {409, "conflict"};
  if (dynamic_cast<const store::Unavailable*>(&e)) return {503, "store_unavailable"};
  if (dynamic_cast<const ingest::ImageSizeError*>(&e)) return {400, "wrong_size"};
  if (dynamic_cast<const ingest::ImageError*>(&e)) return {400, "invalid_image"};
  if (dynamic_cast<const mesh::FormatError*>(&e)) return {400, "invalid_mesh"};
  // Thrown while reading a client's JSON (our own serialisation cannot throw: safe_dump).
  if (dynamic_cast<const nlohmann::json::exception*>(&e)) return {400, "invalid_json"};
  if (dynamic_cast<const daemon::NoDevice*>(&e)) return {404, "no_device"};
  if (dynamic_cast<const daemon::DeviceConflict*>(&e)) return {409, "device_busy"};
  if (dynamic_cast<const std::invalid_argument*>(&e)) return {400, "bad_request"};
  return {500, "internal"};
}

Response error_from(const std::exception_ptr& ep, const std::string& context) {
  ErrorKind kind{500, "internal"};
  std::string message = "internal error";
  try {
    if (ep) std::rethrow_exception(ep);
  } catch (const std::exception& e) {
    kind = classify(e);
    message = e.what();
  } catch (...) {
    message = "internal error (not a std::exception)";
  }
  if (kind.status >= 500)
    std::cerr << "fusiond: " << (context.empty() ? "" : context + ": ") << message << "\n";
  return error_response(kind.status, kind.code, message);
}

std::string safe_dump(const nlohmann::json& j) {
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

bool valid_utf8(const std::string& text) {
  try {
    (void)nlohmann::json(text).dump();
    return true;
  } catch (const nlohmann::json::type_error&) {
    return false;
  }
}

std::string clip(const std::string& text, std::size_t max) {
  if (text.size() <= max) return text;
  return text.substr(0, max) + "...";
}

}  // namespace fusion::http
