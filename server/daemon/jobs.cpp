#include "server/daemon/jobs.hpp"

#include <chrono>
#include <iostream>

#include "mesh/io.hpp"
#include "server/daemon/spec.hpp"
#include "server/ingest/image.hpp"
#include "server/pipeline/enhance.hpp"
#include "server/pipeline/fusion.hpp"
#include "server/pipeline/reconstruct.hpp"
#include "server/pipeline/trajectory.hpp"

namespace fusion::daemon {
namespace {

using Clock = std::chrono::steady_clock;

bool ends_with(const std::string& s, std::string_view end) {
  return s.size() >= end.size() && s.compare(s.size() - end.size(), end.size(), end) == 0;
}

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// The record was cancelled or deleted while its job ran.
struct Cancelled {};
// The daemon is stopping; the job goes back to the queue.
struct Interrupted {};

// The enhancement's stats with its 256-bin intensity histograms before and after (for the
// dashboard's charts), when the mesh has colours.
nlohmann::json enhance_stats(const pipeline::EnhanceResult& r) {
  nlohmann::json stats = r.stats;
  if (r.has_histograms)
    stats["histograms"] = {
        {"bins", 256}, {"before", r.histogram_before}, {"after", r.histogram_after}};
  return stats;
}

}  // namespace

StoreFrameSource::StoreFrameSource(const store::BlobStore& blobs,
                                   std::vector<store::FrameRecord> frames,
                                   const proto::Intrinsics& intrinsics, float depth_scale,
                                   std::string name)
    : blobs_(blobs),
      frames_(std::move(frames)),
      k_(intrinsics),
      depth_scale_(depth_scale),
      name_(std::move(name)) {}

bool StoreFrameSource::has_poses() const {
  for (const auto& f : frames_)
    if (!f.pose) return false;
  return !frames_.empty();
}

proto::Frame StoreFrameSource::frame(std::size_t i) const {
  const store::FrameRecord& r = frames_.at(i);
  proto::Frame f;
  f.intrinsics = k_;
  f.depth_scale = depth_scale_;
  f.timestamp = r.timestamp;
  f.T_world_camera = r.pose;
  const std::string depth = blobs_.read(r.depth_key);
  if (ends_with(r.depth_key, ".raw")) {
    // Raw uint16 little-endian, as the stream route stores it (proto/frame-stream.md).
    const std::string& bytes = depth;
    if (bytes.size() != std::size_t{k_.width} * k_.height * 2)
      throw ingest::DatasetError(r.depth_key + ": depth is not the scan's size");
    f.depth.resize(bytes.size() / 2);
    const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
    for (std::size_t i = 0; i < f.depth.size(); ++i)
      f.depth[i] = static_cast<std::uint16_t>(b[2 * i] | (b[2 * i + 1] << 8));
  } else {
    // Another size than the scan's is refused from the header, before decoding.
    f.depth =
        ingest::read_png16(depth, r.depth_key, ingest::ImageSize{k_.width, k_.height}).pixels;
  }
  if (!r.color_key.empty()) {
    f.color = ingest::read_color(blobs_.read(r.color_key), r.color_key,
                                 ingest::ImageSize{k_.width, k_.height})
                  .pixels;
  }
  return f;
}

std::string corrupt_frame_note(const std::string& id, const store::FrameRecord& frame,
                               const std::string& what) {
  const std::string dir = store::frame_key(id, "");
  std::string message = what;
  for (auto at = message.find(dir); at != std::string::npos; at = message.find(dir))
    message.erase(at, dir.size());
  return "frame " + std::to_string(frame.index) + ": " + message;
}

Workers::Workers(store::Store& store, std::shared_ptr<gpu::Context> context,
                 std::string context_error, Metrics& metrics, int threads,
                 LiveFusionOptions live)
    : store_(store),
      context_(std::move(context)),
      context_error_(std::move(context_error)),
      metrics_(metrics),
      threads_(threads) {
  if (context_ && live.enabled)
    live_ = std::make_unique<LiveFusion>(store_, context_, metrics_, live);
}

Workers::~Workers() {
  stop();
}

void Workers::start() {
  std::lock_guard lock(mutex_);
  stopping_ = false;
  interrupt_ = false;
  for (int i = 0; i < threads_; ++i) pool_.emplace_back([this] { loop(); });
  if (live_) live_->start();
}

void Workers::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    interrupt_ = true;
  }
  wake_.notify_all();
  for (auto& t : pool_) t.join();
  pool_.clear();
  if (live_) live_->stop();
}

void Workers::notify() {
  wake_.notify_one();
  if (live_) live_->notify();
}

void Workers::loop() {
  for (;;) {
    {
      std::lock_guard lock(mutex_);
      if (stopping_) return;
    }
    std::optional<store::Record> job;
    try {
      job = store_.claim_next();
    } catch (const std::exception& e) {
      std::cerr << "fusiond: cannot take a job: " << e.what() << "\n";
    }
    if (job) {
      run(*job);
      continue;
    }
    // Nothing queued: sleep until notified (or poll again shortly, in case a notify was missed).
    std::unique_lock lock(mutex_);
    if (stopping_) return;
    wake_.wait_for(lock, std::chrono::milliseconds(500));
  }
}

void Workers::run(const store::Record& record) {
  ++busy_;
  const auto t0 = Clock::now();
  std::string outcome;
  try {
    if (record.kind == store::Kind::Scan)
      run_scan(record);
    else
      run_mesh(record);
    outcome = store::state_name(store::kDone);
  } catch (const Cancelled&) {
    outcome = store::state_name(store::kCancelled);
  } catch (const Interrupted&) {
    store_.requeue(record);
    outcome = "interrupted";
  } catch (const std::exception& e) {
    try {
      store_.fail(record, e.what());
    } catch (const std::exception& e2) {
      std::cerr << "fusiond: cannot record the failure of " << record.id << ": " << e2.what()
                << "\n";
    }
    outcome = store::state_name(store::kFailed);
  }
  metrics_.job_finished(outcome);
  std::cerr << "fusiond: " << store::kind_name(record.kind) << " " << record.id << " " << outcome
            << " after " << seconds_since(t0) << " s (attempt " << record.attempts << ")\n";
  --busy_;
}

void Workers::run_scan(const store::Record& record) {
  const ScanSpec spec = parse_scan_spec(record.spec);
  if (!context_) throw std::runtime_error("no Vulkan device for reconstruction: " + context_error_);
  const std::string& id = record.id;
  // The fusion of the frames so far, when the scan was fused live while it uploaded; else a
  // new one. Either way only the frames not yet read are fused here.
  std::optional<LiveFusion::Taken> live = live_ ? live_->take(id) : std::nullopt;
  std::vector<store::FrameRecord> frames = store_.frames(id);
  std::size_t from = 0;
  if (live) {
    from = live->next_frame;
    if (from > frames.size()) live.reset(), from = 0;  // cannot be: start over
  }
  // A stored frame that no longer decodes (a bad disk, a truncated file) is skipped with a
  // warning, as a capture skips frames with lost packets: one bad frame must not lose the scan.
  std::vector<std::string> corrupt = live ? std::move(live->corrupt) : std::vector<std::string>{};
  {
    StoreFrameSource all(store_.blobs(), frames, spec.intrinsics, spec.depth_scale, id);
    std::vector<store::FrameRecord> good;
    for (std::size_t i = from; i < frames.size(); ++i) {
      try {
        (void)all.frame(i);
        good.push_back(frames[i]);
      } catch (const store::Unavailable&) {
        throw;  // the blob store is down, the frame is not corrupt: this attempt fails
      } catch (const std::runtime_error& e) {  // ImageError, DatasetError, unreadable file
        corrupt.push_back(corrupt_frame_note(id, frames[i], e.what()));
        std::cerr << "fusiond: scan " << id << ": frame " << frames[i].index
                  << " skipped as corrupt: " << e.what() << "\n";
      }
    }
    const std::size_t fused_before = live ? live->frames.total : 0;
    if (good.empty() && fused_before == 0 && !corrupt.empty())
      throw std::runtime_error("every one of the scan's " + std::to_string(frames.size()) +
                               " stored frames is corrupt (first: " + corrupt.front() + ")");
    frames = std::move(good);
  }
  StoreFrameSource source(store_.blobs(), std::move(frames), spec.intrinsics, spec.depth_scale,
                          spec.name.empty() ? id : spec.name);
  auto check = [&] {
    if (interrupt_) throw Interrupted{};
    if (!store_.still_running(record)) throw Cancelled{};
  };
  check();
  store_.set_progress(record, "integrating", 0);
  auto last = Clock::now();
  auto progress = [&](std::size_t done, std::size_t total) {
    check();
    if (done == total) {
      store_.set_progress(record, "meshing", 0.8);
    } else if (seconds_since(last) > 0.1) {
      store_.set_progress(record, "integrating", 0.8 * double(done) / double(total));
      last = Clock::now();
    }
  };
  auto t = Clock::now();
  // A job's error is read by API clients: the options are named as their request named them.
  pipeline::validate(spec.reconstruct, pipeline::Naming::Fields);
  std::unique_ptr<pipeline::Fusion> fusion =
      live ? std::move(live->fusion)
           : std::make_unique<pipeline::Fusion>(context_, spec.intrinsics, spec.reconstruct);
  pipeline::FusedFrames run = live ? std::move(live->frames) : pipeline::FusedFrames{};
  if (!live) run.name = source.name();
  pipeline::fuse_frames(*fusion, source, run, progress);
  if (source.size() == 0) store_.set_progress(record, "meshing", 0.8);
  check();
  pipeline::ReconstructResult result = pipeline::conclude(context_, *fusion, run);
  fusion.reset();  // its GPU memory, before enhancement takes more
  metrics_.stage("reconstruct", seconds_since(t));
  // How much of the work was done while the scan uploaded.
  result.stats["live"] = {{"fused_live", live.has_value()},
                          {"frames_read_live", from},
                          {"frames_read_by_job", source.size()}};

  const store::Kind scan = store::Kind::Scan;
  store_.put_output(scan, id, kRawMesh, mesh::write_mesh(result.mesh, mesh::Format::Ply));
  nlohmann::json stats = result.stats;
  stats["frames_skipped_corrupt"] = corrupt.size();
  if (!corrupt.empty()) {
    if (!stats["warnings"].is_array()) stats["warnings"] = nlohmann::json::array();
    stats["warnings"].push_back(std::to_string(corrupt.size()) +
                                " stored frames skipped as corrupt");
    stats["corrupt_frames"] = corrupt;
  }
  if (pipeline::any_stage(spec.enhance)) {
    check();
    store_.set_progress(record, "enhancing", 0.85);
    t = Clock::now();
    pipeline::EnhanceOptions e = spec.enhance;
    e.context = context_;
    mesh::Arrays enhanced = result.mesh;
    stats["enhance"] = enhance_stats(pipeline::enhance(enhanced, e));
    metrics_.stage("enhance", seconds_since(t));
    store_.put_output(scan, id, kEnhancedMesh, mesh::write_mesh(enhanced, mesh::Format::Ply));
  }
  check();
  store_.set_progress(record, "writing", 0.95);
  t = Clock::now();
  store_.put_output(scan, id, kTrajectory, pipeline::format_trajectory(result.trajectory));
  store_.put_output(scan, id, kPreview, ingest::encode_png(result.preview_normals));
  store_.put_output(scan, id, kPreviewColor, ingest::encode_png(result.preview_color));
  metrics_.stage("write", seconds_since(t));
  if (!store_.complete(record, stats)) throw Cancelled{};
}

void Workers::run_mesh(const store::Record& record) {
  const std::string& id = record.id;
  pipeline::EnhanceOptions e =
      parse_enhance(record.spec.value("enhance", nlohmann::json::object()), "enhance");
  e.context = context_;
  e.fit_backend = context_ ? pipeline::EnhanceOptions::FitBackend::Gpu
                           : pipeline::EnhanceOptions::FitBackend::Cpu;
  store_.set_progress(record, "reading", 0.05);
  const std::string input = record.spec.at("input").get<std::string>();
  mesh::ReadResult read = mesh::read_mesh(store_.read_blob(store::input_key(id, input)), std::nullopt, input);
  if (interrupt_) throw Interrupted{};
  store_.set_progress(record, "enhancing", 0.1);
  auto t = Clock::now();
  pipeline::EnhanceResult r = pipeline::enhance(read.mesh, e);
  metrics_.stage("enhance", seconds_since(t));
  if (!store_.still_running(record)) throw Cancelled{};
  store_.set_progress(record, "writing", 0.95);
  store_.put_output(store::Kind::Mesh, id, kMeshOutput,
                    mesh::write_mesh(read.mesh, mesh::Format::Ply));
  nlohmann::json stats = enhance_stats(r);
  stats["warnings"] = read.warnings;
  if (!store_.complete(record, stats)) throw Cancelled{};
}

}  // namespace fusion::daemon
