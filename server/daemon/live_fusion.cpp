#include "server/daemon/live_fusion.hpp"

#include <algorithm>
#include <cstdio>
#include <deque>
#include <iostream>

#include "server/daemon/jobs.hpp"
#include "server/daemon/spec.hpp"
#include "server/ingest/image.hpp"
#include "server/pipeline/trajectory.hpp"

namespace fusion::daemon {
namespace {

using Clock = std::chrono::steady_clock;

double seconds(Clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

constexpr std::size_t kMaxPath = 512;  // camera positions kept for the status' plot

}  // namespace

std::string entity_tag(const std::string& bytes) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
  char text[24];
  std::snprintf(text, sizeof text, "\"%016llx\"", static_cast<unsigned long long>(h));
  return text;
}

struct LiveFusion::Session {
  std::string id;
  std::optional<ScanSpec> spec;
  std::string error;  // why it is not fused live (bad spec, GPU failure); empty otherwise
  store::State state = store::kReceiving;  // the record's state at the last poll
  // Admission: the GPU memory it reserves out of the total, once admitted.
  bool admitted = false;
  std::uint64_t reserve = 0;
  std::string waiting;  // why it is not admitted yet
  // The fusion, touched only by the worker whose turn it is (busy) or by take().
  bool busy = false;
  std::uint64_t last_turn = 0;
  std::unique_ptr<pipeline::Fusion> fusion;
  pipeline::FusedFrames frames;
  std::vector<std::string> corrupt;
  std::size_t next_frame = 0;  // store index of the first frame not yet read
  std::size_t limit = 0;       // the options' max_frames (0: all)
  // Figures (under the LiveFusion's mutex).
  std::int64_t received = 0;
  std::deque<std::pair<std::int64_t, Clock::time_point>> seen;  // (frame count, first seen)
  std::size_t lost = 0;
  std::string tracking = "waiting for frames";
  double inlier_fraction = 0, last_lag_s = 0, fuse_s = 0;
  std::vector<std::array<double, 3>> path;
  std::size_t path_stride = 1, path_count = 0;
  std::vector<pipeline::StampedPose> trajectory;
  // Previews.
  std::optional<LivePreview> shaded, color;
  bool stale = false;  // fused since the last preview
  Clock::time_point last_render{};
  double render_s = 0;  // what the last one cost

  std::size_t pending() const {
    std::size_t have = static_cast<std::size_t>(std::max<std::int64_t>(received, 0));
    if (limit) have = std::min(have, limit);
    return have > next_frame ? have - next_frame : 0;
  }
};

LiveFusion::LiveFusion(store::Store& store, std::shared_ptr<gpu::Context> context,
                       Metrics& metrics, LiveFusionOptions options)
    : store_(store), context_(std::move(context)), metrics_(metrics), options_(options) {
  if (options_.workers < 1 || options_.max_sessions < 1)
    throw std::invalid_argument("live fusion needs at least one worker and one session");
  std::uint64_t mb = options_.gpu_memory_mb;
  if (mb == 0 && context_) mb = (context_->limits().device_local_heap_bytes >> 20) / 2;
  budget_bytes_ = std::max<std::uint64_t>(mb, 1) << 20;
}

LiveFusion::~LiveFusion() {
  stop();
}

void LiveFusion::start() {
  std::lock_guard lock(mutex_);
  if (!options_.enabled || !context_ || !threads_.empty()) return;
  stopping_ = false;
  for (int i = 0; i < options_.workers; ++i) threads_.emplace_back([this] { loop(); });
}

void LiveFusion::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  for (auto& t : threads_) t.join();
  threads_.clear();
  std::lock_guard lock(mutex_);
  sessions_.clear();
  retained_.clear();
  ended_.clear();
  reserved_ = 0;
}

void LiveFusion::notify() {
  {
    std::lock_guard lock(mutex_);
    last_poll_ = {};
  }
  wake_.notify_all();
}

std::size_t LiveFusion::sessions() const {
  std::lock_guard lock(mutex_);
  return sessions_.size();
}

std::uint64_t LiveFusion::reserved_bytes() const {
  std::lock_guard lock(mutex_);
  return reserved_;
}

// Called with mutex_ held and the session not busy.
void LiveFusion::drop_locked(const std::string& id) {
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return;
  release_locked(*it->second);
  sessions_.erase(it);
  ended_.insert(id);
}

void LiveFusion::poll() {
  // What the store says, read without the lock (SQLite may wait for a writer).
  std::vector<store::Record> open;
  std::optional<std::string> after;
  for (;;) {
    auto page = store_.list(store::Kind::Scan, store::kReceiving, 1000, after);
    open.insert(open.end(), page.begin(), page.end());
    if (page.size() < 1000) break;
    after = page.back().id;
  }
  std::vector<std::string> others;
  {
    std::lock_guard lock(mutex_);
    for (const auto& [id, s] : sessions_) others.push_back(id);
    for (const auto& [id, p] : retained_) others.push_back(id);
  }
  std::map<std::string, store::Record> now;
  std::vector<std::string> order;  // open scans, oldest first
  for (auto& r : open) {
    order.push_back(r.id);
    now.emplace(r.id, std::move(r));
  }
  for (const std::string& id : others) {
    if (now.count(id)) continue;
    try {
      now.emplace(id, store_.get(store::Kind::Scan, id));
    } catch (const store::NotFound&) {
    }
  }

  const auto t = Clock::now();
  std::unique_lock lock(mutex_);
  // Sessions of scans that are over, deleted or gone elsewhere end (a finished scan's session
  // waits for its job to take it over).
  for (auto it = sessions_.begin(); it != sessions_.end();) {
    auto rec = now.find(it->first);
    Session& s = *it->second;
    const bool keep = rec != now.end() && (rec->second.state == store::kReceiving ||
                                           rec->second.state == store::kQueued ||
                                           rec->second.state == store::kRunning);
    if (!keep && !s.busy) {
      release_locked(s);
      it = sessions_.erase(it);
      continue;
    }
    if (rec != now.end()) {
      s.state = rec->second.state;
      if (rec->second.frames > s.received) {
        s.received = rec->second.frames;
        s.seen.emplace_back(s.received, t);
      }
    }
    ++it;
  }
  // New open scans get a session.
  for (auto& [id, rec] : now) {
    if (rec.state != store::kReceiving || sessions_.count(id) || ended_.count(id)) continue;
    auto s = std::make_shared<Session>();
    s->id = id;
    s->state = rec.state;
    s->received = rec.frames;
    if (rec.frames > 0) s->seen.emplace_back(rec.frames, t);
    try {
      s->spec = parse_scan_spec(rec.spec);
      s->limit = s->spec->reconstruct.max_frames;
      s->frames.name = s->spec->name.empty() ? id : s->spec->name;
      const std::uint64_t own = s->spec->reconstruct.max_gpu_memory_mb;
      s->reserve = own ? own << 20 : budget_bytes_ / std::uint64_t(options_.max_sessions);
    } catch (const std::exception& e) {
      s->error = e.what();
    }
    sessions_.emplace(id, std::move(s));
  }
  for (auto it = retained_.begin(); it != retained_.end();) {
    auto rec = now.find(it->first);
    const bool running = rec != now.end() && (rec->second.state == store::kQueued ||
                                              rec->second.state == store::kRunning);
    it = running ? std::next(it) : retained_.erase(it);
  }
  for (auto it = ended_.begin(); it != ended_.end();)
    it = now.count(*it) && now.at(*it).state == store::kReceiving ? std::next(it) : ended_.erase(it);
  // Admission, oldest first (ids are random; creation order is the store's), while both the
  // session count and the memory allow.
  std::size_t admitted = 0;
  for (const auto& [id, s] : sessions_) admitted += s->admitted;
  for (const std::string& id : order) {
    auto it = sessions_.find(id);
    if (it == sessions_.end()) continue;
    Session& s = *it->second;
    if (s.admitted || !s.error.empty()) continue;
    if (admitted >= std::size_t(options_.max_sessions)) {
      s.waiting = "waiting: " + std::to_string(options_.max_sessions) + " scans are being fused";
    } else if (reserved_ + s.reserve > budget_bytes_) {
      s.waiting = "waiting for GPU memory (" + std::to_string(s.reserve >> 20) + " MiB; " +
                  std::to_string((budget_bytes_ - reserved_) >> 20) + " of " +
                  std::to_string(budget_bytes_ >> 20) + " MiB free)";
    } else {
      s.admitted = true;
      s.waiting.clear();
      reserved_ += s.reserve;
      ++admitted;
    }
  }
  last_poll_ = t;
}

std::shared_ptr<LiveFusion::Session> LiveFusion::next_session() {
  // Round robin: the admitted, idle session with work that waited longest for its turn.
  const auto t = Clock::now();
  std::shared_ptr<Session> best;
  for (const auto& [id, s] : sessions_) {
    if (s->busy || !s->admitted || !s->error.empty()) continue;
    const bool preview_due = s->stale && seconds(t - s->last_render) >= preview_interval(*s);
    if (!s->pending() && !preview_due) continue;
    if (!best || s->last_turn < best->last_turn) best = s;
  }
  return best;
}

void LiveFusion::loop() {
  for (;;) {
    std::shared_ptr<Session> s;
    {
      std::unique_lock lock(mutex_);
      if (stopping_) return;
      const bool poll_due =
          seconds(Clock::now() - last_poll_) >= options_.poll_s || last_poll_ == Clock::time_point{};
      if (poll_due) {
        last_poll_ = Clock::now();  // one worker polls; the others go on
        lock.unlock();
        try {
          poll();
        } catch (const std::exception& e) {
          std::cerr << "fusiond: live fusion cannot read the store: " << e.what() << "\n";
        }
        lock.lock();
        if (stopping_) return;
      }
      s = next_session();
      if (!s) {
        wake_.wait_for(lock, std::chrono::duration<double>(options_.poll_s / 2));
        continue;
      }
      s->busy = true;
      s->last_turn = ++serial_;
    }
    bool ok = true;
    try {
      turn(*s);
    } catch (const std::exception& e) {
      // A GPU or budget failure: this scan is no longer fused live; its job redoes it at finish
      // and reports the error there.
      std::lock_guard lock(mutex_);
      s->error = std::string("live fusion stopped: ") + e.what();
      ok = false;
    }
    {
      std::lock_guard lock(mutex_);
      s->busy = false;
      if (!ok) {
        s->fusion.reset();  // frees its GPU memory now
        release_locked(*s);
        std::cerr << "fusiond: scan " << s->id << ": " << s->error << "\n";
      }
    }
    idle_.notify_all();
  }
}

double LiveFusion::preview_interval(const Session& s) const {
  // At least the minimum, and the last preview's cost at most the given fraction of the time.
  return std::max(options_.preview_min_interval_s,
                  s.render_s * (1.0 / options_.preview_time_fraction - 1.0));
}

void LiveFusion::release_locked(Session& s) {
  if (s.admitted) reserved_ -= s.reserve;
  s.admitted = false;
}

void LiveFusion::turn(Session& s) {
  const auto t0 = Clock::now();
  std::size_t from, count;
  {
    std::lock_guard lock(mutex_);
    from = s.next_frame;
    count = std::min(s.pending(), options_.frames_per_turn);
  }
  if (count > 0) {
    std::vector<store::FrameRecord> records = store_.frames(s.id);
    count = std::min(count, records.size() > from ? records.size() - from : 0);
    if (!s.fusion) {
      pipeline::ReconstructOptions o = s.spec->reconstruct;
      if (o.max_gpu_memory_mb == 0) o.max_gpu_memory_mb = std::max<std::uint64_t>(s.reserve >> 20, 1);
      s.fusion = std::make_unique<pipeline::Fusion>(context_, s.spec->intrinsics, o);
    }
    StoreFrameSource source(store_.blobs(), {records.begin() + std::ptrdiff_t(from),
                             records.begin() + std::ptrdiff_t(from + count)},
                            s.spec->intrinsics, s.spec->depth_scale, s.id);
    for (std::size_t i = 0; i < count; ++i) {
      const store::FrameRecord& r = records[from + i];
      std::optional<proto::Frame> f;
      const auto td = Clock::now();
      try {
        f = source.frame(i);
      } catch (const store::Unavailable&) {
        // The blob store cannot be reached now (S3 down past its retries): not a bad frame.
        // This frame and the rest wait for the next turn.
        break;
      } catch (const std::runtime_error& e) {
        std::lock_guard lock(mutex_);
        s.corrupt.push_back(corrupt_frame_note(s.id, r, e.what()));
      }
      s.frames.decode_ms += seconds(Clock::now() - td) * 1000;
      pipeline::FrameResult result;
      if (f) {
        if (f->T_world_camera) s.frames.truth.push_back({f->timestamp, *f->T_world_camera});
        result = s.fusion->add_frame(*f);
        ++s.frames.total;
      }
      const auto t = Clock::now();
      std::lock_guard lock(mutex_);
      s.next_frame = from + i + 1;
      // seen holds (count, first seen) for counts above the frames read: the front is when
      // this frame was first seen, the next after popping when the oldest unread one was.
      if (!s.seen.empty()) s.last_lag_s = seconds(t - s.seen.front().second);
      while (!s.seen.empty() && s.seen.front().first <= std::int64_t(s.next_frame))
        s.seen.pop_front();
      if (!f) continue;
      s.tracking = result.status;
      s.inlier_fraction = result.inlier_fraction;
      if (!result.fused) {
        s.lost += result.status != "no pose";
        continue;
      }
      s.stale = true;
      s.trajectory.push_back({f->timestamp, result.T_world_camera});
      if (s.path_count++ % s.path_stride == 0) {
        const auto& T = result.T_world_camera;
        s.path.push_back({T[3], T[7], T[11]});
        if (s.path.size() >= kMaxPath) {
          // Keep every other point and take half as many from now on.
          std::vector<std::array<double, 3>> half;
          for (std::size_t k = 0; k < s.path.size(); k += 2) half.push_back(s.path[k]);
          s.path = std::move(half);
          s.path_stride *= 2;
        }
      }
    }
  }
  {
    std::lock_guard lock(mutex_);
    s.fuse_s += seconds(Clock::now() - t0);
  }
  metrics_.stage("live_fusion", seconds(Clock::now() - t0));
  if (s.fusion && s.fusion->has_model() && s.stale &&
      seconds(Clock::now() - s.last_render) >= preview_interval(s))
    render_preview(s);
}

void LiveFusion::render_preview(Session& s) {
  const auto t0 = Clock::now();
  ingest::Image8 shaded, color;
  if (!s.fusion->preview(s.fusion->last_pose(), shaded, color, options_.preview_downscale))
    return;
  LivePreview a{ingest::encode_png(shaded), {}}, b{ingest::encode_png(color), {}};
  a.etag = entity_tag(a.png);
  b.etag = entity_tag(b.png);
  const double cost = seconds(Clock::now() - t0);
  metrics_.stage("live_preview", cost);
  std::lock_guard lock(mutex_);
  s.shaded = std::move(a);
  s.color = std::move(b);
  s.stale = false;
  s.last_render = Clock::now();
  s.render_s = cost;
}

std::optional<LiveFusion::Taken> LiveFusion::take(const std::string& id) {
  std::unique_lock lock(mutex_);
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return std::nullopt;
  std::shared_ptr<Session> s = it->second;
  idle_.wait(lock, [&] { return !s->busy; });
  drop_locked(id);
  if (s->shaded) retained_[id] = {std::move(s->shaded), std::move(s->color)};
  if (!s->fusion || !s->error.empty()) return std::nullopt;
  Taken t;
  t.fusion = std::move(s->fusion);
  t.next_frame = s->next_frame;
  t.frames = std::move(s->frames);
  t.corrupt = std::move(s->corrupt);
  return t;
}

void LiveFusion::forget(const std::string& id) {
  std::unique_lock lock(mutex_);
  retained_.erase(id);
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return;
  std::shared_ptr<Session> s = it->second;
  idle_.wait(lock, [&] { return !s->busy; });
  drop_locked(id);
}

nlohmann::json LiveFusion::status(const std::string& id) {
  std::lock_guard lock(mutex_);
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return nullptr;
  const Session& s = *it->second;
  const std::size_t waiting = s.pending();
  double lag = 0;
  if (waiting && !s.seen.empty()) lag = seconds(Clock::now() - s.seen.front().second);
  std::string state = !s.error.empty() ? "stopped"
                      : !s.admitted    ? "waiting"
                      : waiting        ? "fusing"
                                       : "up to date";
  nlohmann::json path = nlohmann::json::array();
  for (const auto& p : s.path) path.push_back({p[0], p[1], p[2]});
  nlohmann::json j = {{"state", state},
                      {"frames_received", s.received},
                      {"frames_read", s.next_frame},
                      {"frames_fused", s.trajectory.size()},
                      {"frames_lost", s.lost},
                      {"frames_corrupt", s.corrupt.size()},
                      {"frames_waiting", waiting},
                      {"lag_s", lag},
                      {"last_frame_lag_s", s.last_lag_s},
                      {"tracking", s.tracking},
                      {"last_inlier_fraction", s.inlier_fraction},
                      {"fusion_s", s.fuse_s},
                      {"preview", s.shaded.has_value()},
                      {"path", path}};
  if (!s.error.empty()) j["error"] = s.error;
  if (!s.waiting.empty() && !s.admitted) j["waiting_for"] = s.waiting;
  return j;
}

std::optional<LivePreview> LiveFusion::preview(const std::string& id, bool color) {
  std::lock_guard lock(mutex_);
  if (auto it = sessions_.find(id); it != sessions_.end())
    return color ? it->second->color : it->second->shaded;
  if (auto it = retained_.find(id); it != retained_.end())
    return color ? it->second.second : it->second.first;
  return std::nullopt;
}

std::optional<std::string> LiveFusion::trajectory(const std::string& id) {
  std::vector<pipeline::StampedPose> poses;
  {
    std::lock_guard lock(mutex_);
    auto it = sessions_.find(id);
    if (it == sessions_.end()) return std::nullopt;
    poses = it->second->trajectory;
  }
  return pipeline::format_trajectory(poses);
}

}  // namespace fusion::daemon
