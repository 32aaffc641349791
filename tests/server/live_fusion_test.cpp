// Live fusion over loopback HTTP: frames posted to an open scan are fused before finish (the
// scan's status says so, the preview answers with an ETag and 304s), a restart mid-scan rebuilds
// the fusion from the stored frames and gives the mesh an uninterrupted run gives, cancel frees
// the scan's GPU memory, two scans uploading at once both fuse, and a scan that does not fit the
// session limit waits and is fused when a slot frees.

#include <gtest/gtest.h>
#include <httplib.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <functional>
#include <set>
#include <thread>

#include "mesh/io.hpp"
#include "tests/server/loopback.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"
#include "tests/support/gpu_test.hpp"

namespace fusion::http {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

class LiveFusionTest : public test::GpuTest, protected test::LoopbackService {
 protected:
  void SetUp() override {
    GpuTest::SetUp();
    k = test::small_intrinsics();
  }
  void TearDown() override {
    stop();
    GpuTest::TearDown();
  }
  void serve(daemon::LiveFusionOptions live = {}) {
    live.poll_s = 0.05;
    live.preview_min_interval_s = 0.05;
    open(test::temp_path("live-fusion"), ctx, live);
    start();
  }
  std::string create_scan(const json& extra = {}) {
    auto r = client->Post("/v1/scans", test::scan_request(k, extra).dump(), "application/json");
    EXPECT_TRUE(r);
    EXPECT_EQ(r->status, 201) << r->body;
    return json::parse(r->body)["id"];
  }
  void post(const std::string& id, const test::UploadFrame& f, httplib::Client* c = nullptr) {
    httplib::MultipartFormDataItems items = {{"depth", f.depth_png, "depth.png", "image/png"},
                                             {"color", f.color_png, "color.png", "image/png"},
                                             {"timestamp", std::to_string(f.timestamp), "", ""},
                                             {"pose", test::pose_text(f.pose), "", ""}};
    auto r = (c ? c : client.get())->Post(("/v1/scans/" + id + "/frames").c_str(), items);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 202) << r->body;
  }
  json scan(const std::string& id, httplib::Client* c = nullptr) {
    auto r = (c ? c : client.get())->Get(("/v1/scans/" + id).c_str());
    EXPECT_TRUE(r && r->status == 200);
    return r ? json::parse(r->body) : json();
  }
  // Polls the scan until `until` holds of its body (or fails after `timeout_s`).
  json wait(const std::string& id, const std::function<bool(const json&)>& until,
            double timeout_s = 120, httplib::Client* c = nullptr) {
    json j;
    const auto t0 = Clock::now();
    while (std::chrono::duration<double>(Clock::now() - t0).count() < timeout_s) {
      j = scan(id, c);
      if (until(j)) return j;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ADD_FAILURE() << "timed out: " << j.dump();
    return j;
  }
  static std::size_t fused(const json& j) {
    return j["live"].is_object() ? j["live"]["frames_fused"].get<std::size_t>() : 0;
  }
  // The raw mesh's vertices, sorted: the same surface whichever order blocks were placed in.
  std::vector<std::array<float, 3>> raw_vertices(const std::string& id) {
    auto r = client->Get(("/v1/scans/" + id + "/mesh?variant=raw").c_str());
    EXPECT_EQ(r->status, 200);
    mesh::Arrays m = mesh::read_mesh(r->body, mesh::Format::Ply, "raw").mesh;
    std::vector<std::array<float, 3>> v(m.positions.begin(), m.positions.end());
    std::sort(v.begin(), v.end());
    return v;
  }
  std::vector<std::array<float, 3>> finish_and_mesh(const std::string& id) {
    EXPECT_EQ(client->Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
    json done = wait(id, [](const json& j) { return j["state"] == "done" || j["state"] == "failed"; });
    EXPECT_EQ(done["state"], "done") << done.dump();
    return raw_vertices(id);
  }

  proto::Intrinsics k;
};

TEST_F(LiveFusionTest, FramesOfAnOpenScanAreFusedBeforeFinishWithACachedPreview) {
  serve();
  const auto frames = test::synthetic_scan(6, k);
  const std::string id = create_scan();
  EXPECT_EQ(client->Get(("/v1/scans/" + id + "/preview.png").c_str())->status, 409);
  for (int i = 0; i < 3; ++i) post(id, frames[i]);
  json j = wait(id, [](const json& j) { return fused(j) == 3 && j["live"]["preview"] == true; });
  EXPECT_EQ(j["state"], "receiving");
  EXPECT_EQ(j["live"]["frames_received"], 3);
  EXPECT_EQ(j["live"]["frames_waiting"], 0);
  EXPECT_EQ(j["live"]["frames_lost"], 0);
  EXPECT_EQ(j["live"]["tracking"], "fused");
  EXPECT_EQ(j["live"]["path"].size(), 3u);
  EXPECT_GE(j["live"]["last_frame_lag_s"].get<double>(), 0.0);

  // The preview: an image of the model at half the frames' size, the same bytes and tag until
  // more frames are fused, a 304 for a poll that names its tag.
  auto p = client->Get(("/v1/scans/" + id + "/preview.png").c_str());
  ASSERT_EQ(p->status, 200) << p->body;
  EXPECT_EQ(p->get_header_value("Content-Type"), "image/png");
  const std::string etag = p->get_header_value("ETag");
  ASSERT_FALSE(etag.empty());
  ingest::Image8 img = ingest::read_color(p->body, "preview");
  EXPECT_EQ(img.width, k.width / 2);
  std::size_t lit = 0;
  for (std::size_t i = 0; i < img.pixels.size(); i += 3) lit += img.pixels[i] > 0;
  EXPECT_GT(lit, img.pixels.size() / 3 / 4) << "a quarter of the preview shows the model";
  auto again = client->Get(("/v1/scans/" + id + "/preview.png").c_str(),
                           {{"If-None-Match", etag}});
  EXPECT_EQ(again->status, 304);
  EXPECT_TRUE(again->body.empty());
  EXPECT_EQ(client->Get(("/v1/scans/" + id + "/preview.png?kind=color").c_str())->status, 200);
  auto traj = client->Get(("/v1/scans/" + id + "/trajectory").c_str());
  ASSERT_EQ(traj->status, 200);
  EXPECT_EQ(std::count(traj->body.begin(), traj->body.end(), '\n'), 1 + 3) << traj->body;

  for (int i = 3; i < 6; ++i) post(id, frames[i]);
  wait(id, [&](const json& j) { return fused(j) == 6 && j["live"]["preview"] == true; });
  // The preview changes once the new frames are fused (polled until its refresh).
  std::string etag2 = etag;
  const auto t0 = Clock::now();
  while (etag2 == etag && Clock::now() - t0 < std::chrono::seconds(30)) {
    etag2 = client->Get(("/v1/scans/" + id + "/preview.png").c_str())->get_header_value("ETag");
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_NE(etag2, etag);

  EXPECT_EQ(client->Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
  json done = wait(id, [](const json& j) { return j["state"] == "done" || j["state"] == "failed"; });
  ASSERT_EQ(done["state"], "done") << done.dump();
  EXPECT_EQ(done["stats"]["live"]["fused_live"], true);
  EXPECT_EQ(done["stats"]["live"]["frames_read_live"], 6);
  EXPECT_EQ(done["stats"]["live"]["frames_read_by_job"], 0);
  EXPECT_EQ(done["stats"]["frames"]["integrated"], 6);
  EXPECT_TRUE(done["live"].is_null()) << "the session ended with the job";
  EXPECT_EQ(workers->live()->sessions(), 0u);
  // Done: the job's full-size preview.
  auto final_preview = client->Get(("/v1/scans/" + id + "/preview.png").c_str());
  ASSERT_EQ(final_preview->status, 200);
  EXPECT_EQ(ingest::read_color(final_preview->body, "preview").width, k.width);
}

TEST_F(LiveFusionTest, ARestartMidScanRebuildsFromTheStoredFramesToTheSameMesh) {
  serve();
  const auto frames = test::synthetic_scan(6, k);
  const json given = {{"poses", "given"}};
  // Uninterrupted.
  const std::string a = create_scan(given);
  for (const auto& f : frames) post(a, f);
  wait(a, [](const json& j) { return fused(j) == 6; });
  const auto uninterrupted = finish_and_mesh(a);
  ASSERT_GT(uninterrupted.size(), 500u);

  // Half the frames, a restart (the fusion state is gone), the rest, finish.
  const std::string b = create_scan(given);
  for (int i = 0; i < 3; ++i) post(b, frames[i]);
  wait(b, [](const json& j) { return fused(j) == 3; });
  restart();  // a new daemon: its live fusion starts empty and rebuilds from the store
  json rebuilt = wait(b, [](const json& j) { return fused(j) == 3; });
  EXPECT_EQ(rebuilt["state"], "receiving");
  for (int i = 3; i < 6; ++i) post(b, frames[i]);
  wait(b, [](const json& j) { return fused(j) == 6; });
  EXPECT_EQ(finish_and_mesh(b), uninterrupted);

  // Without live fusion (finish right after the upload, before a poll could see it) the job
  // fuses everything itself, to the same mesh.
  const std::string c = create_scan(given);
  workers->live()->stop();
  for (const auto& f : frames) post(c, f);
  EXPECT_TRUE(scan(c)["live"].is_null());
  EXPECT_EQ(finish_and_mesh(c), uninterrupted);
}

TEST_F(LiveFusionTest, CancelDuringLiveFusionFreesTheScansGpuMemory) {
  serve();
  const auto frames = test::synthetic_scan(3, k);
  const std::string id = create_scan();
  for (const auto& f : frames) post(id, f);
  wait(id, [](const json& j) { return fused(j) >= 1; });
  EXPECT_EQ(workers->live()->sessions(), 1u);
  EXPECT_GT(workers->live()->reserved_bytes(), 0u);
  ASSERT_EQ(client->Post(("/v1/scans/" + id + "/cancel").c_str())->status, 200);
  EXPECT_EQ(workers->live()->sessions(), 0u);
  EXPECT_EQ(workers->live()->reserved_bytes(), 0u);
  json j = scan(id);
  EXPECT_EQ(j["state"], "cancelled");
  EXPECT_TRUE(j["live"].is_null());
  auto metrics_text = client->Get("/metrics")->body;
  EXPECT_NE(metrics_text.find("fusiond_live_sessions 0"), std::string::npos);
}

TEST_F(LiveFusionTest, TwoScansStreamedAtOnceBothFuseAndAThirdWaitsForASlot) {
  daemon::LiveFusionOptions o;
  o.max_sessions = 2;
  serve(o);
  const auto frames = test::synthetic_scan(4, k);
  const std::string a = create_scan(), b = create_scan();
  std::thread other([&] {
    httplib::Client c("127.0.0.1", server->port());
    c.set_read_timeout(60, 0);
    for (const auto& f : frames) post(b, f, &c);
  });
  for (const auto& f : frames) post(a, f);
  other.join();
  // Both fuse while open, taking turns.
  wait(a, [](const json& j) { return fused(j) == 4; });
  wait(b, [](const json& j) { return fused(j) == 4; });
  EXPECT_EQ(scan(a)["state"], "receiving");

  // A third open scan finds both slots taken: it waits, its frames safe in the store, and is
  // fused as soon as one of the others finishes.
  const std::string c = create_scan();
  post(c, frames[0]);
  json waiting = wait(c, [](const json& j) { return j["live"].is_object(); });
  EXPECT_EQ(waiting["live"]["state"], "waiting");
  EXPECT_NE(waiting["live"]["waiting_for"].get<std::string>().find("2 scans"), std::string::npos)
      << waiting.dump();
  EXPECT_EQ(fused(waiting), 0u);
  EXPECT_EQ(finish_and_mesh(a).empty(), false);
  wait(c, [](const json& j) { return fused(j) == 1; });
  EXPECT_FALSE(finish_and_mesh(b).empty());
  EXPECT_FALSE(finish_and_mesh(c).empty());
}

}  // namespace
}  // namespace fusion::http
