#include "server/http/stream.hpp"

#include <chrono>
#include <cmath>
#include <cstring>

#include "server/http/errors.hpp"
#include "server/http/request_parse.hpp"
#include "server/ingest/image.hpp"

namespace fusion::http {
namespace {

using nlohmann::json;

std::string size_text(std::uint32_t w, std::uint32_t h) {
  std::string s = std::to_string(w);
  s += 'x';
  s += std::to_string(h);
  return s;
}

}  // namespace

StreamUpload::StreamUpload(Api& api, const std::string& scan_id, const StreamLimits& limits,
                           std::optional<std::int64_t> first_frame)
    : api_(api), id_(scan_id), limits_(limits), parser_(limits.max_frame_bytes) {
  if (!store::valid_id(id_))
    throw ApiError(400, "invalid_id", "'" + id_ + "' is not an id (32 lowercase hex digits)");
  store::Record rec = api_.store().get(store::Kind::Scan, id_);
  if (rec.state != store::kReceiving)
    throw store::Conflict("scan " + id_ + " is " + store::state_name(rec.state) +
                          ", not receiving frames");
  spec_ = daemon::parse_scan_spec(rec.spec);
  api_.claim_stream(id_);
  try {
    // The count again under the claim: no other stream can change it now.
    total_ = api_.store().get(store::Kind::Scan, id_).frames;
    if (first_frame && *first_frame != total_) {
      failed_ = true;
      error_ = error_response(409, "frame_count_mismatch",
                              "the stream starts at frame " + std::to_string(*first_frame) +
                                  " but scan " + id_ + " holds " + std::to_string(total_) +
                                  " frames; resume from frame " + std::to_string(total_));
    }
  } catch (...) {
    api_.release_stream(id_);  // no destructor runs for a constructor that throws
    throw;
  }
}

StreamUpload::~StreamUpload() {
  // A batch still in flight (finish() not reached) is waited for before the claim goes.
  try {
    if (in_flight_.valid()) in_flight_.wait();
  } catch (...) {
  }
  api_.release_stream(id_);  // a constructed upload always holds the claim
}

// Checks one parsed frame against the scan and queues it for the next batch.
void StreamUpload::accept(FrameStreamParser::Frame& f) {
  const std::string where = "frame " + std::to_string(stored_ + pending_.size());
  const http::detail::FrameHeader h = http::detail::parse_frame_header(f.header, where);
  store::Store::FrameInput in;
  in.timestamp = h.timestamp.value_or(
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count());
  in.pose = h.pose;
  const std::string& depth_enc = h.depth;
  const std::string& color_enc = h.color;
  if (!in.pose && spec_.reconstruct.poses == pipeline::ReconstructOptions::Poses::Given)
    throw ApiError(400, "bad_frame_header",
                   where + ": pose is required, the scan was created with poses \"given\"");
  const auto& k = spec_.intrinsics;
  if (depth_enc == "raw") {
    const std::size_t want = std::size_t{k.width} * k.height * 2;
    if (f.depth.size() != want)
      throw ApiError(400, "wrong_size",
                     where + ": raw depth of " + std::to_string(f.depth.size()) +
                         " bytes, the scan's " + size_text(k.width, k.height) + " needs " +
                         std::to_string(want));
    in.depth_extension = "raw";
  } else {
    // Another size than the scan's is refused from the header, before decoding (wrong_size).
    ingest::read_png16(f.depth, where + " depth", ingest::ImageSize{k.width, k.height});
    in.depth_extension = "png";
  }
  if (color_enc == "none") {
    if (!f.color.empty())
      throw ApiError(400, "bad_frame_header",
                     where + ": color is \"none\" but a colour payload was sent");
  } else {
    if (f.color.empty())
      throw ApiError(400, "bad_frame_header",
                     where + ": color is \"" + color_enc + "\" but the colour payload is empty");
    const bool is_png = f.color.rfind("\x89PNG", 0) == 0;
    if (is_png != (color_enc == "png"))
      throw ApiError(400, "invalid_image",
                     where + ": the colour payload is not a " + color_enc + " image");
    ingest::read_color(f.color, where + " color", ingest::ImageSize{k.width, k.height});
    in.color_extension = is_png ? "png" : "jpg";
  }
  api_.counters().frame(f.depth.size() + f.color.size());
  in.depth = std::move(f.depth);
  in.color = std::move(f.color);
  if (pending_.empty()) pending_since_ = std::chrono::steady_clock::now();
  pending_.push_back(std::move(in));
}

void StreamUpload::wait_in_flight() {
  if (!in_flight_.valid()) return;
  const std::size_t n = in_flight_frames_;
  in_flight_frames_ = 0;
  total_ = in_flight_.get();
  stored_ += static_cast<std::int64_t>(n);
}

void StreamUpload::flush(bool background) {
  wait_in_flight();
  if (pending_.empty()) return;
  if (!background) {
    total_ = api_.store().add_frames(id_, pending_);
    stored_ += static_cast<std::int64_t>(pending_.size());
    pending_.clear();
    return;
  }
  auto batch = std::make_shared<std::vector<store::Store::FrameInput>>(std::move(pending_));
  pending_.clear();
  in_flight_frames_ = batch->size();
  in_flight_ = std::async(std::launch::async,
                          [this, batch] { return api_.store().add_frames(id_, *batch); });
}

bool StreamUpload::feed(const char* data, std::size_t n) {
  if (failed_) return false;
  try {
    parsed_.clear();
    try {
      parser_.feed(data, n, parsed_);
    } catch (...) {
      // Frames completed before the bad bytes are whole: keep them.
      for (auto& f : parsed_) accept(f);
      throw;
    }
    for (auto& f : parsed_) accept(f);
    parsed_.clear();
    const auto waited = std::chrono::steady_clock::now() - pending_since_;
    if (pending_.size() >= limits_.batch_frames ||
        (!pending_.empty() && waited >= std::chrono::milliseconds(limits_.batch_ms)))
      flush(true);
    return true;
  } catch (...) {
    error_ = error_from(std::current_exception(), "stream " + id_);
  }
  failed_ = true;
  parsed_.clear();
  // Whatever was whole and valid before the error is kept (as on a disconnect).
  try {
    flush(false);
  } catch (...) {
    pending_.clear();
    error_ = error_from(std::current_exception(), "stream " + id_);
  }
  return false;
}

Response StreamUpload::with_counts(Response r) const {
  json j = json::parse(r.body, nullptr, false);
  if (j.is_object()) {
    j["frames_received"] = stored_;
    j["frames"] = total_;
    r.body = safe_dump(j);
    r.body += '\n';
  }
  return r;
}

Response StreamUpload::finish(bool body_complete, const std::string& cut) {
  if (failed_) return with_counts(error_);
  try {
    flush(false);
  } catch (...) {
    return with_counts(error_from(std::current_exception(), "stream " + id_));
  }
  if (parser_.ended()) {
    Response r;
    r.status = 200;
    r.body = json{{"id", id_}, {"frames_received", stored_}, {"frames", total_}}.dump();
    r.body += '\n';
    return r;
  }
  if (!body_complete && !cut.empty()) {
    std::string m = "the stream was cut: " + cut +
                    "; frames received whole are kept, resume from frame " +
                    std::to_string(total_) + " (" + kFirstFrameHeader + ")";
    return with_counts(error_response(408, "stream_too_slow", m));
  }
  std::string m = body_complete ? "the body ended without the end marker"
                                : "the connection broke before the end marker";
  if (parser_.partial_bytes() > 0)
    m += "; the last frame was incomplete (" + std::to_string(parser_.partial_bytes()) +
         " bytes) and was dropped";
  return with_counts(error_response(400, "truncated_stream", m));
}

}  // namespace fusion::http
