#pragma once
// POST /v1/scans/{id}/stream: many frames in one (chunked) request body in the framed binary
// format of proto/frame-stream.md. The body is consumed piecewise as it arrives (never buffered
// whole): FrameStreamParser cuts it into frames, StreamUpload checks each against the scan and
// group-commits them to the store, one durable batch per `batch_frames` frames or `batch_ms`
// milliseconds, committed on a background thread while the next batch is read. Socket-free, so the
// tests drive it directly; server.cpp feeds it from cpp-httplib's content reader.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <future>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/daemon/spec.hpp"
#include "server/http/api.hpp"
#include "server/http/frame_stream.hpp"

namespace fusion::http {

struct StreamLimits {
  std::size_t max_frame_bytes = 32u << 20;  // depth + colour payloads of one frame; more: 413
  std::size_t batch_frames = 32;            // commit after this many frames ...
  int batch_ms = 200;                       // ... or once the oldest pending one waited this long
  /// A stream that sends no byte for idle_s, or fewer than min_bytes_per_s over idle_s, is cut
  /// (408 stream_too_slow), freeing its slot and the scan's stream claim. 0: never.
  double idle_s = 30;
  double min_bytes_per_s = 1024;
};

/// The request header with which a client says which frame number its stream starts at (the
/// scan's frame count it expects); optional.
inline constexpr const char* kFirstFrameHeader = "Fusiond-First-Frame";

/// One stream upload into a receiving scan; it holds the scan's stream claim (Api::claim_stream)
/// while it lives.
class StreamUpload {
 public:
  /// Throws store::NotFound / store::Conflict (not a receiving scan) and ApiError (409
  /// stream_active: another stream holds the scan) before any byte is read. With
  /// `first_frame` (the Fusiond-First-Frame header) other than the scan's frame count, the upload
  /// is failed from the start: feed() stores nothing and finish() answers 409
  /// frame_count_mismatch with the counts.
  StreamUpload(Api& api, const std::string& scan_id, const StreamLimits& limits,
               std::optional<std::int64_t> first_frame = std::nullopt);
  ~StreamUpload();
  StreamUpload(const StreamUpload&) = delete;
  StreamUpload& operator=(const StreamUpload&) = delete;

  /// Consumes body bytes; false once an error stopped the upload (the rest of the body is then
  /// to be ignored, and finish() answers with the error).
  bool feed(const char* data, std::size_t n);
  /// The body is over: `body_complete` false when the connection broke or was cut, `cut` then
  /// says why when the server cut it (too slow: see StreamLimits). Commits the frames received
  /// whole so far and answers: 200 with the counts when the end marker was read, the error of
  /// feed() when it failed, 408 stream_too_slow when cut, 400 truncated_stream otherwise. Every
  /// answer (errors too) carries "frames_received" (stored by this request) and "frames" (the
  /// scan's total).
  Response finish(bool body_complete, const std::string& cut = "");

  /// Frames stored by this request so far.
  std::int64_t frames_received() const { return stored_; }

 private:
  void accept(FrameStreamParser::Frame& f);
  // Commits the pending frames: in the background (the next bytes are parsed meanwhile; at
  // most one batch in flight, batches in order) or before returning. Both first wait for the
  // batch in flight and rethrow its error.
  void flush(bool background);
  void wait_in_flight();
  Response with_counts(Response r) const;

  Api& api_;
  std::string id_;
  StreamLimits limits_;
  daemon::ScanSpec spec_;
  FrameStreamParser parser_;
  std::vector<FrameStreamParser::Frame> parsed_;
  std::vector<store::Store::FrameInput> pending_;
  std::chrono::steady_clock::time_point pending_since_;
  std::future<std::int64_t> in_flight_;  // the scan's frame count once the batch is committed
  std::size_t in_flight_frames_ = 0;
  std::int64_t stored_ = 0, total_ = 0;
  bool failed_ = false;
  Response error_;
};

}  // namespace fusion::http
