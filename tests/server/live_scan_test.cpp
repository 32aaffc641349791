// Live Kinect scans through fusiond's API, with a replay of a synthesized capture standing in
// for the camera: GET /v1/devices lists it, POST /v1/devices/kinect/scans streams its frames
// into the store and the same pipeline as uploads (a mesh of the scene comes out), a second
// scan while one runs is 409, cancelling stops it, a capture cut mid-record (the camera
// unplugged) ends the scan failed with the frames before the break kept, and without a Kinect
// the list is empty and a scan is 404.

#include <gtest/gtest.h>
#include <httplib.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "mesh/io.hpp"
#include "server/http/server.hpp"
#include "server/ingest/kinect/libusb_transport.hpp"
#include "tests/server/loopback.hpp"
#include "tests/server/temp_dir.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/kinect_synth.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

// n (default 4) 640x480 frames of the room corner as a .kcap with video.
fs::path write_room_capture(const fs::path& path, int n = 4) {
  const proto::Intrinsics k = test::kinect_intrinsics();
  const auto poses = test::line({0.9, 0.9, 0.7}, {0.84, 0.95, 0.72}, {0.2, 0.2, 0.15}, n);
  test::RenderOptions ro;
  ro.depth_scale = 1000;
  ro.max_steps = 256;
  test::write_capture(path, test::render_sequence(test::room(), k, poses, ro), {}, true);
  return path;
}

class LiveScanTest : public test::GpuTest, protected test::LoopbackService {
 protected:
  // fusiond with a replay of `capture` as its Kinect.
  void start(const fs::path& capture) {
    open(test::temp_path("live-data"), ctx);
    live = daemon::LiveScans::replay(*store, workers.get(), capture.string());
    api->set_live_scans(live.get());
    LoopbackService::start();
  }
  void TearDown() override {
    stop();
    for (const auto& f : files) fs::remove(f);
    GpuTest::TearDown();
  }
  json get(const std::string& path) {
    auto r = client->Get(path.c_str());
    EXPECT_TRUE(r);
    return r ? json::parse(r->body) : json();
  }
  std::pair<int, json> post(const std::string& path, const json& body) {
    auto r = client->Post(path.c_str(), body.dump(), "application/json");
    EXPECT_TRUE(r);
    return r ? std::pair{r->status, json::parse(r->body)} : std::pair{0, json()};
  }
  json wait_for(const std::string& id, const std::set<std::string>& states, double timeout_s) {
    json j;
    for (auto t0 = Clock::now();
         std::chrono::duration<double>(Clock::now() - t0).count() < timeout_s;) {
      j = get("/v1/scans/" + id);
      if (states.count(j["state"])) return j;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ADD_FAILURE() << "timed out: " << j.dump();
    return j;
  }

  std::vector<fs::path> files;  // captures, removed after the test
};

const json kOptions = {{"voxel_size_m", 0.02}, {"volume_size_m", 1.6}};

TEST_F(LiveScanTest, AReplayedKinectScanFlowsThroughTheStoreAndPipelineToAMesh) {
  files.push_back(write_room_capture(test::temp_path("live-room.kcap")));
  start(files.back());
  json devices = get("/v1/devices");
  ASSERT_EQ(devices["devices"].size(), 1u) << devices.dump();
  EXPECT_EQ(devices["devices"][0]["model"], "1414");
  EXPECT_EQ(devices["devices"][0]["usb_id"], "045e:02ae");
  EXPECT_TRUE(devices["devices"][0]["live_scan"].is_null());

  auto [status, rec] =
      post("/v1/devices/kinect/scans", {{"name", "live"}, {"seconds", 20}, {"options", kOptions}});
  ASSERT_EQ(status, 201) << rec.dump();
  EXPECT_EQ(rec["name"], "live");
  EXPECT_EQ(rec["intrinsics"]["width"], 640);
  EXPECT_EQ(rec["depth_scale"], 1000);
  const std::string id = rec["id"];
  // While it receives (its 20 s run), the camera refuses a second scan.
  auto [busy, err] = post("/v1/devices/kinect/scans", json::object());
  EXPECT_EQ(busy, 409) << err.dump();
  EXPECT_EQ(err["error"]["code"], "device_busy");
  EXPECT_EQ(get("/v1/devices")["devices"][0]["live_scan"], id);
  // Cancelling stops the live scan within its 0.2 s poll, and frees the camera.
  ASSERT_EQ(client->Post(("/v1/scans/" + id + "/cancel").c_str())->status, 200);
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(3);) {
    if (get("/v1/devices")["devices"][0]["live_scan"].is_null()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_TRUE(get("/v1/devices")["devices"][0]["live_scan"].is_null());

  // A scan of the capture's 4 frames reconstructs the room.
  auto [status2, rec2] =
      post("/v1/devices/kinect/scans", {{"seconds", 20}, {"max_frames", 4}, {"options", kOptions}});
  ASSERT_EQ(status2, 201) << rec2.dump();
  const auto t0 = Clock::now();
  json done = wait_for(rec2["id"], {"done", "failed"}, 120);
  ASSERT_EQ(done["state"], "done") << done.dump();
  std::printf("live scan: 4 frames captured and reconstructed in %.2f s\n",
              std::chrono::duration<double>(Clock::now() - t0).count());
  EXPECT_EQ(done["frames"], 4);
  EXPECT_EQ(done["stats"]["frames"]["lost"], 0) << done["stats"].dump();
  auto m = client->Get(("/v1/scans/" + done["id"].get<std::string>() + "/mesh").c_str());
  ASSERT_EQ(m->status, 200);
  mesh::Arrays mesh = mesh::read_mesh(m->body, mesh::Format::Ply, "live").mesh;
  EXPECT_GT(mesh.faces.size(), 1000u);
  EXPECT_FALSE(mesh.colors.empty());
}

TEST_F(LiveScanTest, UnpluggingMidScanEndsItFailedKeepingTheFramesBeforeTheBreak) {
  const fs::path whole = write_room_capture(test::temp_path("live-whole.kcap"));
  files.push_back(whole);
  // Cut the capture inside its last frame's records: replay fails there, as a camera unplugged.
  const fs::path cut = test::temp_path("live-cut.kcap");
  files.push_back(cut);
  fs::copy_file(whole, cut, fs::copy_options::overwrite_existing);
  fs::resize_file(cut, fs::file_size(whole) * 7 / 8 + 5);
  start(cut);
  const auto t0 = Clock::now();
  auto [status, rec] = post("/v1/devices/kinect/scans", {{"seconds", 60}, {"options", kOptions}});
  ASSERT_EQ(status, 201) << rec.dump();
  json failed = wait_for(rec["id"], {"failed", "done", "queued"}, 20);
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  ASSERT_EQ(failed["state"], "failed") << failed.dump();
  EXPECT_LT(s, 10) << "the scan should end at the break, not at its 60 s";
  const std::string error = failed["error"];
  EXPECT_NE(error.find("the Kinect stopped during the live scan"), std::string::npos) << error;
  // The cut lies in the 4th frame's depth packets: the 3 frames before it are kept.
  EXPECT_EQ(failed["frames"], 3);
  // The camera is free again.
  EXPECT_TRUE(get("/v1/devices")["devices"][0]["live_scan"].is_null());
}

TEST_F(LiveScanTest, AReplayFasterThanTheStoreLosesNoFrameAndDoesNotHang) {
  // 40 frames arrive far faster than they are stored (2.5 times the 16 waiting frames the inbox
  // holds, kMaxPending in live_scans.cpp): the replay waits for room, and the scan's error
  // polling must not block on it.
  files.push_back(write_room_capture(test::temp_path("live-forty.kcap"), 40));
  start(files.back());
  auto [status, rec] = post("/v1/devices/kinect/scans",
                            {{"seconds", 30}, {"max_frames", 40}, {"options", kOptions}});
  ASSERT_EQ(status, 201) << rec.dump();
  json queued = wait_for(rec["id"], {"queued", "running", "done", "failed"}, 30);
  EXPECT_NE(queued["state"], "failed") << queued.dump();
  EXPECT_EQ(queued["frames"], 40);
  client->Delete(("/v1/scans/" + rec["id"].get<std::string>()).c_str());
}

TEST(LiveScanNoDevice, WithoutAKinectTheListIsEmptyAndAScanIs404) {
  const fs::path dir = test::fresh_temp_path("live-none");
  {
    store::Store store(dir);
    daemon::Metrics metrics;
    daemon::LiveScans none(
        store, nullptr, [] { return std::vector<ingest::kinect::DeviceInfo>{}; },
        []() -> std::unique_ptr<ingest::kinect::Transport> {
          throw ingest::kinect::NoDeviceError("no Kinect found: none attached in this test");
        });
    Api api(store, nullptr, metrics, nullptr, "no device");
    api.set_live_scans(&none);
    Request get{"GET", "/v1/devices", {}, {}, "", false, {}};
    Response list = api.handle(get);
    ASSERT_EQ(list.status, 200);
    EXPECT_EQ(json::parse(list.body), json({{"devices", json::array()}}));
    Request post{"POST", "/v1/devices/kinect/scans", {}, {}, "{}", false, {}};
    Response r = api.handle(post);
    EXPECT_EQ(r.status, 404) << r.body;
    EXPECT_EQ(json::parse(r.body)["error"]["code"], "no_device");
    EXPECT_NE(r.body.find("no Kinect found"), std::string::npos);
    // Bad bodies are 400 before any device is touched.
    post.body = R"({"secs": 3})";
    EXPECT_EQ(api.handle(post).status, 400);
    post.body = R"({"seconds": -1})";
    EXPECT_EQ(api.handle(post).status, 400);
    post.body = "{";
    EXPECT_EQ(api.handle(post).status, 400);
    Request wrong{"DELETE", "/v1/devices", {}, {}, "", false, {}};
    EXPECT_EQ(api.handle(wrong).status, 405);
    // No scan record was left behind by the refusals.
    EXPECT_EQ(
        json::parse(api.handle({"GET", "/v1/scans", {}, {}, "", false, {}}).body)["scans"].size(),
        0u);

    // The real libusb listing: this machine has no Kinect (CI has no USB), so it is empty and a
    // scan is refused with 404; with a camera attached the list would name it.
    auto usb = daemon::LiveScans::libusb(store, nullptr);
    api.set_live_scans(usb.get());
    const json devices = json::parse(api.handle(get).body)["devices"];
    ASSERT_TRUE(devices.is_array());
    if (devices.empty()) {
      post.body = "{}";
      EXPECT_EQ(api.handle(post).status, 404);
    }
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fusion::http
