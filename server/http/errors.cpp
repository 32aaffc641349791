#include "server/http/errors.hpp"

#include <algorithm>
#include <cctype>
#include <cstring>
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
  if (dynamic_cast<const store::StorageFull*>(&e)) return {507, "insufficient_storage"};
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
  if (kind.status >= 500) {
    // The log keeps the whole message; the client gets it without the server's paths.
    std::cerr << "fusiond: " << (context.empty() ? "" : context + ": ") << message << "\n";
    message = hide_paths(message);
    if (kind.status == 507)
      message = "the server's disk is full; retry once there is room (" + message + ")";
  }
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

std::string hide_paths(const std::string& text) {
  auto starts_token = [&](std::size_t i) {
    return i == 0 || std::strchr(" \t'\"(=[,", text[i - 1]) != nullptr;
  };
  auto ends_token = [&](std::size_t j) {
    const char c = text[j];
    if (std::isspace(static_cast<unsigned char>(c)) || std::strchr("'\"),;]", c)) return true;
    return c == ':' && (j + 1 == text.size() || text[j + 1] == ' ');
  };
  std::string out;
  std::size_t i = 0;
  while (i < text.size()) {
    if (text[i] != '/' || !starts_token(i)) {
      out += text[i++];
      continue;
    }
    std::size_t j = i;
    while (j < text.size() && !ends_token(j)) ++j;
    const std::string token = text.substr(i, j - i);
    if (std::count(token.begin(), token.end(), '/') >= 2) {
      const std::string name = token.substr(token.find_last_of('/') + 1);
      out += name.empty() ? "(a server directory)" : name;
    } else {
      out += token;  // "/" alone or "/name": no directory to hide
    }
    i = j;
  }
  return out;
}

std::string clip(const std::string& text, std::size_t max) {
  if (text.size() <= max) return text;
  return text.substr(0, max) + "...";
}

}  // namespace fusion::http
