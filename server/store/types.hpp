#pragma once
// The store's vocabulary, shared by the record store, the blob store and their users: what a
// record is, its states, the errors the API maps to 404/409, and the keys blobs are stored under.

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "proto/frame.hpp"

namespace fusion::store {

/// No scan or mesh with that id (the API answers 404).
class NotFound : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The request does not fit the record's state, e.g. a frame for a finished scan (409).
class Conflict : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The store cannot be reached or used (a database down, a bad --store URL): a fault (503 on
/// /readyz), not bad input.
class Unavailable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The database is damaged, or its rows and the blobs disagree beyond what a crash leaves: the
/// daemon must not start (the message says what was found and what to do).
class StoreMismatch : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// What a record is: a scan (frames uploaded, then reconstructed) or a mesh-enhancement job.
enum class Kind { Scan, Mesh };
const char* kind_name(Kind kind);  // "scan", "mesh"

/// A record's state. Stored and shown as its name (state_name), the API's spelling.
enum class State { Receiving, Queued, Running, Done, Failed, Cancelled };
const char* state_name(State state);  // "receiving", "queued", ...
/// The state with that name; nullopt for anything else.
std::optional<State> parse_state(std::string_view name);
inline constexpr State kStates[] = {State::Receiving, State::Queued, State::Running,
                                    State::Done,      State::Failed, State::Cancelled};

inline constexpr State kReceiving = State::Receiving;
inline constexpr State kQueued = State::Queued;
inline constexpr State kRunning = State::Running;
inline constexpr State kDone = State::Done;
inline constexpr State kFailed = State::Failed;
inline constexpr State kCancelled = State::Cancelled;

/// Whether `id` has the form ids are made in (32 lowercase hex digits): the check that keeps
/// ids in URLs and keys from naming other objects ("..", "/", "%2e").
bool valid_id(std::string_view id);
/// A fresh random id (32 lowercase hex digits), or `bytes` random bytes as hex.
std::string random_hex(int bytes);
/// Seconds since the epoch (this machine's clock).
double now_s();

/// One scan or mesh job.
struct Record {
  std::string id;
  Kind kind = Kind::Scan;
  std::string name;
  State state = State::Receiving;
  std::string stage;
  double progress = 0;
  std::int64_t frames = 0;
  nlohmann::json spec;              // what the client asked for (intrinsics, depth_scale, options)
  nlohmann::json stats;             // null until done
  std::string error;                // why it failed; empty otherwise
  int attempts = 0;                 // how many times a worker started it
  double created = 0, updated = 0;  // seconds since the epoch
  // The fencing token of the claim that handed this record to a worker (0 when not claimed):
  // every later claim of the job gets a larger one, and only the holder of the current one
  // may report progress, complete or fail it.
  std::int64_t lease = 0;
};

/// One acknowledged frame; its images are blobs under these keys (color empty when none).
struct FrameRecord {
  std::int64_t index = 0;
  double timestamp = 0;
  std::optional<proto::Pose> pose;
  std::string depth_key, color_key;
};

/// Blob keys: "<scans|meshes>/<id>/" holds everything of a record; frames under "frames/",
/// outputs under "out/", a mesh job's upload as "input.<ext>".
std::string record_prefix(Kind kind, const std::string& id);
std::string frame_key(const std::string& scan_id, const std::string& file_name);
std::string output_key(Kind kind, const std::string& id, const std::string& file_name);
std::string input_key(const std::string& mesh_id, const std::string& file_name);

}  // namespace fusion::store
