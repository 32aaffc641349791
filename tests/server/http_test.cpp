// fusiond over real loopback HTTP (cpp-httplib client against the daemon's server, jobs on the
// GPU test context): the whole scan flow to enhanced mesh downloads, a mesh job, 8 concurrent
// uploaders, oversized bodies and traversal in URLs, DELETE freeing files, and kill -9 of the
// real fusiond binary during a job followed by a restart that completes it; a lost database
// whose quarantined scan is re-imported and reconstructed.

#include <gtest/gtest.h>
#include <httplib.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "mesh/io.hpp"
#include "server/http/server.hpp"
#include "tests/server/loopback.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"
#include "tests/support/gpu_test.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

httplib::Result post_frame(httplib::Client& c, const std::string& id, const test::UploadFrame& f,
                           bool with_pose = false) {
  httplib::MultipartFormDataItems items = {{"depth", f.depth_png, "depth.png", "image/png"},
                                           {"color", f.color_png, "color.png", "image/png"},
                                           {"timestamp", std::to_string(f.timestamp), "", ""}};
  if (with_pose) items.push_back({"pose", test::pose_text(f.pose), "", ""});
  return c.Post(("/v1/scans/" + id + "/frames").c_str(), items);
}

// Polls GET path until its state is one of `states` (or the timeout); returns the last body.
json wait_for(httplib::Client& c, const std::string& path, const std::set<std::string>& states,
              double timeout_s, int poll_ms = 50) {
  json j;
  const auto t0 = Clock::now();
  while (std::chrono::duration<double>(Clock::now() - t0).count() < timeout_s) {
    if (auto r = c.Get(path.c_str()); r && r->status == 200) {
      j = json::parse(r->body);
      if (states.count(j["state"])) return j;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(poll_ms));
  }
  ADD_FAILURE() << "timed out waiting for " << path << ": " << j.dump();
  return j;
}

// Polls the scan until live fusion has read `frames` of its frames.
void wait_for_live(httplib::Client& c, const std::string& id, int frames) {
  const auto t0 = Clock::now();
  json j;
  while (std::chrono::duration<double>(Clock::now() - t0).count() < 120) {
    j = json::parse(c.Get(("/v1/scans/" + id).c_str())->body);
    if (j["live"].is_object() && j["live"]["frames_read"] == frames) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ADD_FAILURE() << "live fusion did not read " << frames << " frames: " << j.dump();
}

void expect_json_error(const httplib::Result& r, int status, const std::string& code) {
  ASSERT_TRUE(r) << httplib::to_string(r.error());
  EXPECT_EQ(r->status, status) << r->body;
  json j = json::parse(r->body, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << r->body;
  EXPECT_EQ(j["error"]["code"], code) << r->body;
}

// The daemon in this process: store, one worker on the test GPU context, API and HTTP server.
class HttpTest : public test::GpuTest, protected test::LoopbackService {
 protected:
  void SetUp() override {
    GpuTest::SetUp();
    open(test::temp_path("http"), ctx);
    ServerOptions o;
    o.max_body_bytes = 4u << 20;
    start(o);
    k = test::small_intrinsics();
  }
  void TearDown() override {
    stop();
    GpuTest::TearDown();
  }
  std::string create_scan(const json& extra = {}) {
    auto r = client->Post("/v1/scans", test::scan_request(k, extra).dump(), "application/json");
    EXPECT_TRUE(r);
    EXPECT_EQ(r->status, 201) << r->body;
    return json::parse(r->body)["id"];
  }

  proto::Intrinsics k;
};

// A stop() that comes before serve() has started (fusiond's SIGTERM watcher firing just after
// start) is kept: serve() returns instead of serving forever. Then stops racing the start, many
// times, each of which must end serve() too.
TEST(HttpServerStop, AStopBeforeOrWhileServingStartsIsNeverLost) {
  test::LoopbackService s;
  s.open(test::fresh_temp_path("http-stop"), nullptr);
  ServerOptions o;
  o.host = "127.0.0.1";
  o.port = 0;
  for (int round = 0; round < 30; ++round) {
    HttpServer server(*s.api, o);
    server.bind();
    std::atomic<bool> returned{false};
    if (round == 0) server.stop();  // strictly before serve()
    std::thread serving([&] {
      server.serve();
      returned = true;
    });
    if (round > 0) {
      // Racing the start: anywhere from at once to a few milliseconds in.
      std::this_thread::sleep_for(std::chrono::microseconds(round * 150));
      server.stop();
    }
    const auto t0 = Clock::now();
    while (!returned && Clock::now() - t0 < std::chrono::seconds(5))
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    EXPECT_TRUE(returned) << "round " << round << ": serve() did not return after stop()";
    if (!returned) server.stop();  // once serving, a stop reaches it: do not hang the suite
    serving.join();
    if (!returned) break;
  }
}

TEST_F(HttpTest, ScanUploadedFrameByFrameBecomesADownloadableEnhancedMesh) {
  constexpr int kFrames = 10;
  const auto frames = test::synthetic_scan(kFrames, k);
  const std::string id = create_scan(
      {{"enhance",
        {{"subdivide", 1}, {"smooth", "isotropic"}, {"iterations", 3}, {"equalize", "global"}}}});
  for (int i = 0; i < kFrames; ++i) {
    auto r = post_frame(*client, id, frames[i]);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 202) << r->body;
    EXPECT_EQ(json::parse(r->body)["frames"], i + 1);
  }
  auto fin = client->Post(("/v1/scans/" + id + "/finish").c_str());
  ASSERT_EQ(fin->status, 202) << fin->body;
  json done = wait_for(*client, "/v1/scans/" + id, {"done", "failed"}, 120);
  ASSERT_EQ(done["state"], "done") << done.dump();
  EXPECT_DOUBLE_EQ(done["progress"].get<double>(), 1.0);
  EXPECT_EQ(done["frames"], kFrames);
  EXPECT_EQ(done["stats"]["frames"]["total"], kFrames);
  EXPECT_EQ(done["stats"]["frames"]["lost"], 0);
  ASSERT_TRUE(done["stats"].contains("enhance"));

  // The enhanced mesh (the default variant) lies on the scene and has about 4x the raw faces.
  auto enhanced = client->Get(("/v1/scans/" + id + "/mesh").c_str());
  ASSERT_EQ(enhanced->status, 200);
  EXPECT_EQ(enhanced->get_header_value("Content-Type"), "model/ply");
  auto raw = client->Get(("/v1/scans/" + id + "/mesh?variant=raw").c_str());
  ASSERT_EQ(raw->status, 200);
  mesh::Arrays me = mesh::read_mesh(enhanced->body, mesh::Format::Ply, "enhanced").mesh;
  mesh::Arrays mr = mesh::read_mesh(raw->body, mesh::Format::Ply, "raw").mesh;
  ASSERT_GT(mr.faces.size(), 500u);
  EXPECT_NEAR(double(me.faces.size()) / mr.faces.size(), 4.0, 0.5);
  EXPECT_TRUE(me.has_colors());
  std::vector<double> err;
  const test::Scene scene = test::room();
  for (const auto& p : me.positions)
    err.push_back(std::abs(scene.distance(test::transform(frames[0].pose, {p[0], p[1], p[2]}))));
  std::sort(err.begin(), err.end());
  EXPECT_LT(err[err.size() / 2], 0.025) << "median distance to the scene, m";

  for (const char* f : {"obj", "off", "stl"}) {
    auto r = client->Get(("/v1/scans/" + id + "/mesh?format=" + f).c_str());
    ASSERT_EQ(r->status, 200) << f;
    auto back = mesh::read_mesh(r->body, std::nullopt, f).mesh;
    EXPECT_EQ(back.faces.size(), me.faces.size()) << f;
  }
  auto glb = client->Get(("/v1/scans/" + id + "/mesh?format=glb").c_str());
  ASSERT_EQ(glb->status, 200);
  EXPECT_EQ(glb->body.substr(0, 4), "glTF");

  auto traj = client->Get(("/v1/scans/" + id + "/trajectory").c_str());
  ASSERT_EQ(traj->status, 200);
  EXPECT_EQ(std::count(traj->body.begin(), traj->body.end(), '\n') -
                std::count(traj->body.begin(), traj->body.end(), '#'),
            kFrames)
      << traj->body;
  auto preview = client->Get(("/v1/scans/" + id + "/preview.png").c_str());
  ASSERT_EQ(preview->status, 200);
  ingest::Image8 img = ingest::read_color(preview->body, "preview");
  EXPECT_EQ(img.width, k.width);
  EXPECT_EQ(img.height, k.height);

  auto list = client->Get("/v1/scans?state=done");
  ASSERT_EQ(list->status, 200);
  EXPECT_EQ(json::parse(list->body)["scans"][0]["id"], id);
  auto metrics_text = client->Get("/metrics")->body;
  EXPECT_NE(metrics_text.find("fusiond_frames_ingested_total 10"), std::string::npos);
  EXPECT_NE(metrics_text.find("fusiond_stage_seconds_count{stage=\"reconstruct\"} 1"),
            std::string::npos);

  // DELETE frees the files.
  const fs::path rdir = dir / "scans" / id;
  ASSERT_TRUE(fs::exists(rdir / "out" / "mesh-enhanced.ply"));
  auto del = client->Delete(("/v1/scans/" + id).c_str());
  EXPECT_EQ(del->status, 204);
  EXPECT_FALSE(fs::exists(rdir));
  expect_json_error(client->Get(("/v1/scans/" + id).c_str()), 404, "not_found");
}

TEST_F(HttpTest, MeshJobsEnhanceUploadedMeshesAndReportFailures) {
  const std::string ply = mesh::write_mesh(test::box_mesh({0, 0, 0}, {0.5, 0.5, 0.5}),
                                           mesh::Format::Ply, {.ascii = true});
  auto r = client->Post("/v1/meshes?subdivide=1&name=box", ply, "model/ply");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string id = json::parse(r->body)["id"];
  json done = wait_for(*client, "/v1/meshes/" + id, {"done", "failed"}, 60);
  ASSERT_EQ(done["state"], "done") << done.dump();
  auto m = client->Get(("/v1/meshes/" + id + "/mesh?format=off").c_str());
  ASSERT_EQ(m->status, 200);
  EXPECT_EQ(mesh::read_mesh(m->body, mesh::Format::Off, "off").mesh.faces.size(), 48u);

  // Equalization needs vertex colours: the job fails and says so; the daemon carries on.
  auto bad = client->Post("/v1/meshes?equalize=global", ply, "model/ply");
  ASSERT_EQ(bad->status, 201) << bad->body;
  const std::string bad_id = json::parse(bad->body)["id"];
  json failed = wait_for(*client, "/v1/meshes/" + bad_id, {"done", "failed"}, 60);
  EXPECT_EQ(failed["state"], "failed");
  EXPECT_NE(failed["error"].get<std::string>().find("colo"), std::string::npos) << failed.dump();
  expect_json_error(client->Get(("/v1/meshes/" + bad_id + "/mesh").c_str()), 409, "not_done");
  EXPECT_EQ(client->Delete(("/v1/meshes/" + id).c_str())->status, 204);
  EXPECT_FALSE(fs::exists(dir / "meshes" / id));
}

TEST_F(HttpTest, EightConcurrentUploadersNumberEveryFrameOnceWithoutA5xx) {
  const auto frames = test::synthetic_scan(1, k);
  const std::string id = create_scan();
  constexpr int kClients = 8, kEach = 6;
  std::vector<std::thread> threads;
  std::mutex m;
  std::vector<int> statuses, counts;
  for (int t = 0; t < kClients; ++t)
    threads.emplace_back([&] {
      httplib::Client c("127.0.0.1", server->port());
      for (int i = 0; i < kEach; ++i) {
        auto r = post_frame(c, id, frames[0]);
        std::lock_guard lock(m);
        statuses.push_back(r ? r->status : -1);
        if (r && r->status == 202) counts.push_back(json::parse(r->body)["frames"]);
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(std::count(statuses.begin(), statuses.end(), 202), kClients * kEach);
  std::sort(counts.begin(), counts.end());
  for (int i = 0; i < int(counts.size()); ++i) EXPECT_EQ(counts[i], i + 1);
  EXPECT_EQ(store->frames(id).size(), std::size_t(kClients * kEach));
}

TEST_F(HttpTest, ALostDatabaseIsQuarantinedAndItsReimportedScanReconstructs) {
  constexpr int kFrames = 10;
  const auto frames = test::synthetic_scan(kFrames, k);
  const std::string id = create_scan();
  for (const auto& f : frames) ASSERT_EQ(post_frame(*client, id, f)->status, 202);
  // The daemon stops and its database is lost (every row, the scan's included).
  shut_down();
  for (const char* f : {"fusiond.db", "fusiond.db-wal", "fusiond.db-shm"}) fs::remove(dir / f);
  {
    // What starting fusiond (quarantine) and then fusiond --reimport-quarantine do.
    store::Store s(dir);
    const store::Recovery r = s.recover();
    EXPECT_EQ(r.quarantined_dirs, 1);
    EXPECT_THROW(s.get(store::Kind::Scan, id), store::NotFound);
    const auto back = s.reimport_quarantine();
    ASSERT_EQ(back.size(), 1u);
    EXPECT_TRUE(back[0].recreated);
    EXPECT_EQ(back[0].frames, kFrames);
    EXPECT_EQ(back[0].left, 0) << back[0].note;
  }
  ServerOptions o;
  o.max_body_bytes = 4u << 20;
  restart(o);
  json scan = json::parse(client->Get(("/v1/scans/" + id).c_str())->body);
  EXPECT_EQ(scan["state"], "receiving");
  EXPECT_EQ(scan["frames"], kFrames);
  EXPECT_EQ(scan["name"], "room");
  ASSERT_EQ(client->Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
  json done = wait_for(*client, "/v1/scans/" + id, {"done", "failed"}, 120);
  ASSERT_EQ(done["state"], "done") << done.dump();
  EXPECT_EQ(done["stats"]["frames"]["total"], kFrames);
  EXPECT_EQ(done["stats"]["frames"]["lost"], 0);
  auto mesh = client->Get(("/v1/scans/" + id + "/mesh?variant=raw").c_str());
  ASSERT_EQ(mesh->status, 200);
  EXPECT_GT(mesh::read_mesh(mesh->body, mesh::Format::Ply, "mesh").mesh.faces.size(), 500u);
}

TEST_F(HttpTest, OversizedBodiesAndTraversalGetJsonErrorsAndChangeNothing) {
  const std::string id = create_scan();
  std::string huge(5u << 20, 'x');  // over the 4 MiB limit of this server
  expect_json_error(client->Post("/v1/meshes?subdivide=1", huge, "model/ply"), 413,
                    "payload_too_large");
  httplib::MultipartFormDataItems items = {{"depth", huge, "depth.png", "image/png"}};
  expect_json_error(client->Post(("/v1/scans/" + id + "/frames").c_str(), items), 413,
                    "payload_too_large");
  auto t = client->Get("/v1/scans/..%2F..%2F..%2Fetc%2Fpasswd/mesh");
  ASSERT_TRUE(t);
  EXPECT_GE(t->status, 400);
  EXPECT_LT(t->status, 500);
  EXPECT_TRUE(json::parse(t->body).contains("error"));
  expect_json_error(client->Get("/v1/scans/%2e%2e/trajectory"), 400, "invalid_id");
  expect_json_error(client->Post("/v1/scans", "{\"intrinsics\":", "application/json"), 400,
                    "invalid_json");
  EXPECT_EQ(store->get(store::Kind::Scan, id).frames, 0);
  EXPECT_EQ(store->list(store::Kind::Mesh, std::nullopt, 10, std::nullopt).size(), 0u);
  EXPECT_EQ(client->Get("/healthz")->status, 200);
}

// The real binary, started and killed like a service.
class Daemon {
 public:
  explicit Daemon(const fs::path& data) : data_(data) {}
  ~Daemon() {
    if (pid_ > 0) kill(SIGKILL);
  }
  void start() {
    const fs::path port_file = data_.string() + ".port";
    fs::remove(port_file);
    pid_ = ::fork();
    if (pid_ == 0) {
      const std::string data = data_.string(), pf = port_file.string();
      ::execl(FUSIOND_BINARY, FUSIOND_BINARY, "--listen", "127.0.0.1:0", "--data", data.c_str(),
              "--port-file", pf.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    const auto t0 = Clock::now();
    while (!fs::exists(port_file) && Clock::now() - t0 < std::chrono::seconds(20))
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(fs::exists(port_file)) << "fusiond did not start";
    std::ifstream(port_file) >> port_;
  }
  void kill(int sig) {
    ::kill(pid_, sig);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  int port() const { return port_; }

 private:
  fs::path data_;
  pid_t pid_ = -1;
  int port_ = 0;
};

TEST(FusiondProcess, KillNineDuringAJobThenRestartCompletesItWithEveryAcknowledgedFrame) {
  const fs::path data = test::fresh_temp_path("crash");
  const proto::Intrinsics k = test::small_intrinsics();
  constexpr int kFrames = 30;
  const auto frames = test::synthetic_scan(kFrames, k);
  std::string id;
  {
    Daemon d(data);
    ASSERT_NO_FATAL_FAILURE(d.start());
    httplib::Client c("127.0.0.1", d.port());
    auto r = c.Post("/v1/scans", test::scan_request(k).dump(), "application/json");
    ASSERT_EQ(r->status, 201) << r->body;
    id = json::parse(r->body)["id"];
    int acknowledged = 0;
    for (const auto& f : frames) {
      auto fr = post_frame(c, id, f);
      ASSERT_TRUE(fr);
      if (fr->status == 202) ++acknowledged;
    }
    ASSERT_EQ(acknowledged, kFrames);
    ASSERT_EQ(c.Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
    json running = wait_for(c, "/v1/scans/" + id, {"running", "done", "failed"}, 30, 2);
    ASSERT_EQ(running["state"], "running") << "the job ended before it could be killed";
    d.kill(SIGKILL);
  }
  {
    Daemon d(data);
    ASSERT_NO_FATAL_FAILURE(d.start());
    httplib::Client c("127.0.0.1", d.port());
    json done = wait_for(c, "/v1/scans/" + id, {"done", "failed"}, 120);
    ASSERT_EQ(done["state"], "done") << done.dump();
    EXPECT_EQ(done["attempts"], 2);
    EXPECT_EQ(done["frames"], kFrames);
    EXPECT_EQ(done["stats"]["frames"]["total"], kFrames);
    EXPECT_EQ(done["stats"]["frames"]["integrated"], kFrames);
    auto mesh = c.Get(("/v1/scans/" + id + "/mesh").c_str());
    ASSERT_EQ(mesh->status, 200);
    EXPECT_GT(mesh::read_mesh(mesh->body, mesh::Format::Ply, "mesh").mesh.faces.size(), 500u);
    d.kill(SIGTERM);
  }
  fs::remove_all(data);
  fs::remove(data.string() + ".port");
}

}  // namespace
}  // namespace fusion::http

namespace fusion::http {
namespace {

// Overwrites a stored file's bytes (a bad disk) and returns what it held.
std::string damage(const fs::path& file) {
  std::string before = store::read_file(file);
  std::ofstream(file, std::ios::binary | std::ios::trunc) << "\x89PNG\r\n\x1a\n garbage";
  return before;
}

TEST_F(HttpTest, OneCorruptStoredFrameIsSkippedWithAWarningAndTheScanEndsDone) {
  constexpr int kFrames = 8;
  const auto frames = test::synthetic_scan(kFrames, k);
  // Live fusion waits until the frame is damaged, then reads every frame: it skips the corrupt
  // one, and the job that takes its fusion over reports it.
  workers->live()->stop();
  const std::string id = create_scan();
  for (int i = 0; i < kFrames; ++i) ASSERT_EQ(post_frame(*client, id, frames[i])->status, 202);
  damage(dir / store->frames(id).at(3).depth_key);
  workers->live()->start();
  wait_for_live(*client, id, kFrames);
  ASSERT_EQ(client->Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
  json done = wait_for(*client, "/v1/scans/" + id, {"done", "failed"}, 120);
  ASSERT_EQ(done["state"], "done") << done.dump();
  EXPECT_EQ(done["stats"]["frames_skipped_corrupt"], 1);
  EXPECT_EQ(done["stats"]["frames"]["total"], kFrames - 1);
  ASSERT_EQ(done["stats"]["corrupt_frames"].size(), 1u);
  const std::string warning = done["stats"]["corrupt_frames"][0];
  EXPECT_EQ(warning.rfind("frame 3: ", 0), 0u) << warning;
  EXPECT_EQ(warning.find(dir.string()), std::string::npos) << warning;
  EXPECT_EQ(warning.find("scans/"), std::string::npos) << warning;
  EXPECT_EQ(done["stats"]["live"]["frames_read_live"], kFrames);
}

TEST_F(HttpTest, AFailedScanRetriedEndsDoneAndOnlyAFailedOneCanBeRetried) {
  constexpr int kFrames = 6;
  const auto frames = test::synthetic_scan(kFrames, k);
  // Frames fused live before the damage below would stay fused; this test is about the job
  // finding its stored frames damaged.
  workers->live()->stop();
  const std::string id = create_scan();
  for (int i = 0; i < kFrames; ++i) ASSERT_EQ(post_frame(*client, id, frames[i])->status, 202);
  expect_json_error(client->Post(("/v1/scans/" + id + "/retry").c_str()), 409, "conflict");
  std::vector<std::pair<fs::path, std::string>> saved;
  for (const auto& f : store->frames(id))
    saved.emplace_back(dir / f.depth_key, damage(dir / f.depth_key));
  ASSERT_EQ(client->Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
  json failed = wait_for(*client, "/v1/scans/" + id, {"done", "failed"}, 120);
  ASSERT_EQ(failed["state"], "failed") << failed.dump();
  EXPECT_NE(failed["error"].get<std::string>().find("6 stored frames is corrupt"),
            std::string::npos)
      << failed.dump();
  for (const auto& [file, bytes] : saved) std::ofstream(file, std::ios::binary) << bytes;
  auto retry = client->Post(("/v1/scans/" + id + "/retry").c_str());
  ASSERT_EQ(retry->status, 202) << retry->body;
  EXPECT_EQ(json::parse(retry->body)["state"], "queued");
  json done = wait_for(*client, "/v1/scans/" + id, {"done", "failed"}, 120);
  ASSERT_EQ(done["state"], "done") << done.dump();
  EXPECT_EQ(done["stats"]["frames_skipped_corrupt"], 0);
  EXPECT_EQ(done["stats"]["frames"]["total"], kFrames);
  expect_json_error(client->Post(("/v1/scans/" + id + "/retry").c_str()), 409, "conflict");
  expect_json_error(client->Post("/v1/scans/0123456789abcdef0123456789abcdef/retry"), 404,
                    "not_found");
}

}  // namespace
}  // namespace fusion::http
