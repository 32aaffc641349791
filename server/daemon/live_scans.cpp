#include "server/daemon/live_scans.hpp"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <iostream>
#include <mutex>
#include <system_error>
#include <thread>
#include <vector>

#include "server/daemon/spec.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/kinect/camera.hpp"
#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/libusb_transport.hpp"
#include "server/ingest/kinect/replay_transport.hpp"
#include "server/ingest/kinect/stream.hpp"
#include "server/pipeline/reconstruct.hpp"

namespace fusion::daemon {

namespace kinect = ingest::kinect;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

struct LiveScans::Session {
  std::string id;
  double seconds = 10;
  std::int64_t max_frames = 0;  // 0: no limit
  std::unique_ptr<kinect::Transport> transport;
  std::unique_ptr<kinect::Camera> camera;
  kinect::Calibration calibration;
  std::atomic<bool> stop{false}, finished{false};
  std::thread thread;
};

namespace {

// What the event thread hands over: an intact depth frame and the newest video frame then.
struct Pending {
  kinect::RawFrame depth;
  std::shared_ptr<const std::vector<std::uint8_t>> video;
};

// Frames assembled on the transport's thread, waiting to be decoded and stored.
struct Inbox {
  std::mutex mutex;
  std::condition_variable room;  // signalled when pending frames were taken, or on stopping
  bool wait_when_full = false;   // a replay waits for room (no frame lost); a live camera drops
  bool stopping = false;
  kinect::StreamParser depth{kinect::kDepth11}, video{kinect::kBayer};
  std::shared_ptr<const std::vector<std::uint8_t>> latest_video;
  std::deque<Pending> pending;
  std::uint64_t dropped = 0;  // frames the store could not keep up with
  std::uint64_t waited = 0;   // times a replay waited for room
};

// About half a second of camera frames: room for a group commit's latency.
constexpr std::size_t kMaxPending = 16;

// Decodes and PNG-encodes a batch of frames for the store, the frames spread over the cores
// (encoding is most of a frame's cost: about 25 ms of 30 on one core).
std::vector<store::Store::FrameInput> encode_frames(const std::deque<Pending>& batch,
                                                    std::size_t count,
                                                    const kinect::DepthDecoder& decoder) {
  std::vector<store::Store::FrameInput> out(count);
  auto work = [&](std::size_t first, std::size_t step) {
    std::vector<std::uint8_t> rgb(kinect::kWidth * kinect::kHeight * 3);
    for (std::size_t i = first; i < count; i += step) {
      const Pending& p = batch[i];
      store::Store::FrameInput& f = out[i];
      f.depth = ingest::encode_png16(
          {kinect::kWidth, kinect::kHeight, decoder.decode(p.depth.data)}, ingest::PngSpeed::Fast);
      if (p.video) {
        kinect::demosaic_grbg(*p.video, kinect::kWidth, kinect::kHeight, rgb);
        f.color =
            ingest::encode_png({kinect::kWidth, kinect::kHeight, 3, rgb}, ingest::PngSpeed::Fast);
        f.color_extension = "png";
      }
      f.timestamp = static_cast<double>(p.depth.host_ns) * 1e-9;
    }
  };
  const std::size_t threads =
      std::min<std::size_t>(count, std::max(1u, std::thread::hardware_concurrency()));
  std::exception_ptr error;
  std::mutex error_mutex;
  auto guarded = [&](std::size_t first, std::size_t step) {
    try {
      work(first, step);
    } catch (...) {
      std::lock_guard lock(error_mutex);
      error = std::current_exception();
    }
  };
  std::vector<std::thread> helpers;
  std::size_t started = 1;  // shares run by a helper: 1 .. started-1
  for (; started < threads; ++started) {
    try {
      helpers.emplace_back(guarded, started, threads);
    } catch (const std::system_error&) {
      break;  // no thread to be had: this one runs the rest
    }
  }
  guarded(0, threads);  // threads >= 1: count > 0
  for (std::size_t t = started; t < threads; ++t) guarded(t, threads);
  for (auto& h : helpers) h.join();
  if (error) std::rethrow_exception(error);
  return out;
}

}  // namespace

LiveScans::LiveScans(store::Store& store, Workers* workers, Lister list, Opener open)
    : store_(&store), workers_(workers), list_(std::move(list)), open_(std::move(open)) {}

std::unique_ptr<LiveScans> LiveScans::libusb(store::Store& store, Workers* workers) {
  return std::make_unique<LiveScans>(store, workers, kinect::list_libusb_kinects,
                                     kinect::open_libusb_transport);
}

std::unique_ptr<LiveScans> LiveScans::replay(store::Store& store, Workers* workers,
                                             const std::string& capture) {
  const kinect::DeviceInfo device = kinect::ReplayTransport(capture).device();
  return std::make_unique<LiveScans>(
      store, workers, [device] { return std::vector<kinect::DeviceInfo>{device}; },
      [capture]() -> std::unique_ptr<kinect::Transport> {
        return std::make_unique<kinect::ReplayTransport>(capture);
      });
}

LiveScans::~LiveScans() {
  std::lock_guard lock(mutex_);
  for (auto& s : sessions_) s->stop = true;
  for (auto& s : sessions_)
    if (s->thread.joinable()) s->thread.join();
}

json LiveScans::devices() {
  std::string busy;
  {
    std::lock_guard lock(mutex_);
    for (auto& s : sessions_)
      if (!s->finished) busy = s->id;
  }
  json list = json::array();
  for (const kinect::DeviceInfo& d : list_()) {
    std::string model = "unknown";
    try {
      model = kinect::model_name(kinect::model_of(d));
    } catch (const std::invalid_argument&) {
    }
    char ids[16];
    std::snprintf(ids, sizeof ids, "%04x:%04x", d.vendor_id, d.product_id);
    json j = {{"kind", "kinect"}, {"model", model}, {"usb_id", ids}, {"serial", d.serial}};
    j["live_scan"] = busy.empty() ? json() : json(busy);
    list.push_back(j);
  }
  return {{"devices", list}};
}

store::Record LiveScans::start(const json& body) {
  if (!body.is_object()) throw SpecError("invalid_json", "body: not a JSON object");
  for (const auto& [key, value] : body.items())
    if (key != "name" && key != "seconds" && key != "max_frames" && key != "options")
      throw SpecError("unknown_field",
                      "unknown field '" + key + "' (known: name, seconds, max_frames, options)");
  auto session = std::make_unique<Session>();
  if (body.contains("seconds")) {
    const json& v = body["seconds"];
    if (!v.is_number() || !(v.get<double>() > 0) || v.get<double>() > 3600)
      throw SpecError("invalid_field", "seconds: a number in (0, 3600]");
    session->seconds = v.get<double>();
  }
  if (body.contains("max_frames")) {
    const json& v = body["max_frames"];
    if (!v.is_number_integer() || v.get<std::int64_t>() < 1 || v.get<std::int64_t>() > 1000000)
      throw SpecError("invalid_field", "max_frames: an integer in 1..1000000");
    session->max_frames = v.get<std::int64_t>();
  }
  std::string name = "kinect";
  if (body.contains("name")) {
    if (!body["name"].is_string()) throw SpecError("invalid_field", "name: not a string");
    name = body["name"].get<std::string>();
  }

  std::lock_guard lock(mutex_);
  // Reap the scans that ended; refuse a second one on the camera.
  for (auto it = sessions_.begin(); it != sessions_.end();) {
    if ((*it)->finished) {
      (*it)->thread.join();
      it = sessions_.erase(it);
    } else {
      throw DeviceConflict("the Kinect is busy with live scan " + (*it)->id);
    }
  }
  try {
    session->transport = open_();
  } catch (const kinect::NoDeviceError& e) {
    throw NoDevice(e.what());
  }
  try {
    session->camera = std::make_unique<kinect::Camera>(*session->transport);
    session->calibration = kinect::parse_calibration(session->camera->read_calibration());
  } catch (const std::exception& e) {
    throw DeviceConflict(std::string("the Kinect cannot scan: ") + e.what());
  }
  const proto::Intrinsics k = kinect::depth_intrinsics(session->calibration);
  json spec = {{"name", name},
               {"intrinsics", pipeline::intrinsics_json(k)},
               {"depth_scale", 1000},
               {"options", body.value("options", json::object())}};
  parse_scan_spec(spec);  // the options, checked as for an upload
  store::Record rec = store_->create_scan(name, spec);
  session->id = rec.id;
  Session& s = *session;
  sessions_.push_back(std::move(session));
  s.thread = std::thread([this, &s] { run(s); });
  return rec;
}

void LiveScans::run(Session& s) {
  auto inbox = std::make_shared<Inbox>();
  std::string failure, storing_error;
  std::int64_t stored = 0;
  try {
    const kinect::DepthDecoder decoder(s.calibration, s.calibration.registration.has_value());
    const auto handler = [inbox](std::uint8_t ep, std::span<const std::uint8_t> packet,
                                 std::uint64_t host_ns) {
      std::unique_lock lock(inbox->mutex);
      if (ep == kinect::kEndpointDepth) {
        if (!inbox->depth.push(packet, host_ns)) return;
        if (inbox->wait_when_full && inbox->pending.size() >= kMaxPending) {
          ++inbox->waited;
          inbox->room.wait(lock,
                           [&] { return inbox->pending.size() < kMaxPending || inbox->stopping; });
        }
        if (inbox->pending.size() >= kMaxPending) {
          ++inbox->dropped;
          return;
        }
        inbox->pending.push_back({inbox->depth.take_frame(), inbox->latest_video});
      } else if (ep == kinect::kEndpointVideo && inbox->video.push(packet, host_ns)) {
        inbox->latest_video =
            std::make_shared<const std::vector<std::uint8_t>>(inbox->video.take_frame().data);
      }
    };
    s.camera->start_depth(handler);
    s.camera->start_video(handler);
    auto* replay = dynamic_cast<kinect::ReplayTransport*>(s.transport.get());
    inbox->wait_when_full = replay != nullptr;
    if (replay) replay->play();
    const auto t0 = Clock::now();
    bool cancelled = false;
    int polls = 0;
    for (;;) {
      std::deque<Pending> batch;
      {
        std::lock_guard lock(inbox->mutex);
        batch.swap(inbox->pending);
      }
      inbox->room.notify_all();
      // The frames still wanted, encoded in parallel and committed as one group (one syncfs and
      // one transaction, as a stream's batch).
      std::size_t take = batch.size();
      if (s.max_frames) take = std::min<std::size_t>(take, s.max_frames - stored);
      if (take > 0) {
        try {
          store_->add_frames(s.id, encode_frames(batch, take, decoder));
          stored += static_cast<std::int64_t>(take);
        } catch (const store::Conflict&) {
          cancelled = true;  // cancelled or deleted through the API
        } catch (const store::NotFound&) {
          cancelled = true;
        } catch (const std::exception& e) {
          storing_error = e.what();  // the camera is stopped below, as on any other end
        }
      }
      if (cancelled || !storing_error.empty() || (s.max_frames && stored >= s.max_frames)) break;
      if (const std::string e = s.transport->error(); !e.empty()) {
        // Store what arrived intact before the break (one more pass), then end.
        if (failure.empty()) {
          failure = e;
          continue;
        }
        break;
      }
      if (s.stop) {
        failure = "fusiond stopped during the live scan";
        break;
      }
      if (std::chrono::duration<double>(Clock::now() - t0).count() >= s.seconds) break;
      // Cancelled or deleted through the API while no frame arrives: notice it within 0.2 s.
      if (++polls % 10 == 0) {
        try {
          if (store_->get(store::Kind::Scan, s.id).state != store::kReceiving) cancelled = true;
        } catch (const store::NotFound&) {
          cancelled = true;
        }
        if (cancelled) break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    {
      std::lock_guard lock(inbox->mutex);
      inbox->stopping = true;  // a waiting handler returns, so the streams can stop
    }
    inbox->room.notify_all();
    // The camera's stop sequence (its register writes fail on an unplugged device: ignored),
    // then the streams themselves: no callback runs after this (the transport waits for the
    // last one).
    for (auto stop : {&kinect::Camera::stop_video, &kinect::Camera::stop_depth}) {
      try {
        ((*s.camera).*stop)();
      } catch (const std::exception&) {
      }
    }
    s.transport->stop_stream(kinect::kEndpointVideo);
    s.transport->stop_stream(kinect::kEndpointDepth);
    if (!cancelled) {
      if (!storing_error.empty())
        store_->fail(s.id, "storing the live scan's frames failed (" + std::to_string(stored) +
                               " frames stored): " + storing_error);
      else if (!failure.empty())
        store_->fail(s.id, "the Kinect stopped during the live scan (" + std::to_string(stored) +
                               " frames stored): " + failure);
      else if (stored == 0)
        store_->fail(s.id, "no intact depth frame arrived from the Kinect in " +
                               std::to_string(s.seconds) + " s");
      else {
        store_->finish(s.id);
        if (workers_) workers_->notify();
      }
    }
  } catch (const std::exception& e) {
    try {
      store_->fail(s.id, std::string("live scan: ") + e.what());
    } catch (const std::exception& e2) {
      std::cerr << "fusiond: cannot record the failure of live scan " << s.id << ": " << e2.what()
                << "\n";
    }
  }
  std::uint64_t dropped = 0, waited = 0;
  {
    std::lock_guard lock(inbox->mutex);
    dropped = inbox->dropped;
    waited = inbox->waited;
  }
  std::cerr << "fusiond: live scan " << s.id << " ended, " << stored << " frames stored, "
            << dropped << " dropped (storing fell behind the camera)"
            << (waited ? ", the replay waited " + std::to_string(waited) + " times for room" : "")
            << (failure.empty() ? "" : ": " + failure)
            << (storing_error.empty() ? "" : ": " + storing_error) << "\n";
  s.finished = true;
}

}  // namespace fusion::daemon
