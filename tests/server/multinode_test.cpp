// fusiond on several "machines": one api node and two worker nodes, separate processes sharing
// one PostgreSQL (a throwaway cluster) and one blob directory. Scans are uploaded through the
// api node; one worker is killed with SIGKILL in the middle of a job; the other takes the job
// over once its lease runs out. Every scan ends done exactly once (the fencing token: only one
// "done" in the workers' logs), with every acknowledged frame, and every mesh downloads from
// the api node, with a PostgreSQL restart mid-run. Worker nodes serve only the probes.

#include <gtest/gtest.h>
#include <httplib.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "mesh/io.hpp"
#include "tests/server/fusiond_node.hpp"
#include "tests/server/pg_cluster.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::test {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

TEST(MultiNode, AKilledWorkersJobIsTakenOverAndEveryScanEndsDoneExactlyOnce) {
  std::string why;
  PgCluster* pg = PgCluster::shared(&why);
  if (!pg) GTEST_SKIP() << "no PostgreSQL for this test: " << why;
  const fs::path root = fresh_temp_path("multinode");
  const std::string url = pg->fresh_database();
  const std::string blobs = (root / "blobs").string();
  fs::create_directories(blobs);
  const std::vector<std::string> shared = {"--store", url, "--blobs", blobs, "--lease-s", "2"};
  auto with = [&](std::vector<std::string> extra) {
    extra.insert(extra.begin(), shared.begin(), shared.end());
    return extra;
  };
  Node api(root / "api", with({"--role", "api"}));
  Node w1(root / "w1", with({"--role", "worker"}));
  Node w2(root / "w2", with({"--role", "worker"}));
  ASSERT_NO_FATAL_FAILURE(api.start());  // creates the schema
  ASSERT_NO_FATAL_FAILURE(w1.start());
  ASSERT_NO_FATAL_FAILURE(w2.start());

  // Worker nodes answer the probes only.
  httplib::Client wc("127.0.0.1", w1.port());
  EXPECT_EQ(wc.Get("/healthz")->status, 200);
  EXPECT_EQ(wc.Get("/v1/scans")->status, 404);
  EXPECT_NE(wc.Get("/v1/scans")->body.find("not_served"), std::string::npos);

  httplib::Client c("127.0.0.1", api.port());
  c.set_read_timeout(60, 0);
  EXPECT_EQ(c.Get("/readyz")->status, 200) << c.Get("/readyz")->body;
  const proto::Intrinsics k = small_intrinsics();
  constexpr int kScans = 3, kFrames = 24;
  const auto frames = synthetic_scan(kFrames, k);
  std::vector<std::string> ids;
  for (int s = 0; s < kScans; ++s) {
    auto r = c.Post("/v1/scans", scan_request(k).dump(), "application/json");
    ASSERT_EQ(r->status, 201) << r->body;
    ids.push_back(json::parse(r->body)["id"]);
    for (const auto& f : frames) {
      httplib::MultipartFormDataItems items = {
          {"depth", f.depth_png, "depth.png", "image/png"},
          {"color", f.color_png, "color.png", "image/png"},
          {"timestamp", std::to_string(f.timestamp), "", ""}};
      auto fr = c.Post(("/v1/scans/" + ids.back() + "/frames").c_str(), items);
      ASSERT_TRUE(fr);
      ASSERT_EQ(fr->status, 202) << fr->body;
    }
  }
  EXPECT_EQ(api.metric("fusiond_workers_busy"), 0);  // the api node runs no jobs
  for (const auto& id : ids)
    ASSERT_EQ(c.Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);

  // Kill -9 whichever worker is running a job first.
  Node* victim = nullptr;
  for (auto t0 = Clock::now(); !victim && Clock::now() - t0 < std::chrono::seconds(60);) {
    for (Node* w : {&w1, &w2})
      if (w->metric("fusiond_workers_busy") >= 1) victim = w;
    if (!victim) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(victim) << "no worker started a job";
  victim->kill(SIGKILL);
  Node& survivor = victim == &w1 ? w2 : w1;
  pg->restart();  // mid-run: every node reconnects, no job is lost

  std::map<std::string, json> done;
  for (auto t0 = Clock::now(); done.size() < ids.size() && Clock::now() - t0 < std::chrono::seconds(240);) {
    for (const auto& id : ids) {
      auto r = c.Get(("/v1/scans/" + id).c_str());
      if (!r || r->status != 200) continue;
      json j = json::parse(r->body);
      if (j["state"] == "done" || j["state"] == "failed") done[id] = j;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_EQ(done.size(), ids.size()) << survivor.read_log();
  const std::string logs = survivor.read_log() + victim->read_log();
  int taken_over = 0;
  for (const auto& id : ids) {
    const json& j = done[id];
    ASSERT_EQ(j["state"], "done") << j.dump();
    EXPECT_EQ(j["frames"], kFrames);
    EXPECT_EQ(j["stats"]["frames"]["integrated"], kFrames);
    taken_over += j["attempts"].get<int>() == 2;
    EXPECT_EQ(count(logs, "scan " + id + " done"), 1u) << logs;  // completed exactly once
    auto mesh = c.Get(("/v1/scans/" + id + "/mesh").c_str());
    ASSERT_EQ(mesh->status, 200);
    EXPECT_GT(mesh::read_mesh(mesh->body, mesh::Format::Ply, "mesh").mesh.faces.size(), 500u);
  }
  EXPECT_EQ(taken_over, 1);  // the killed worker's job, claimed again after its lease
  EXPECT_EQ(api.metric("fusiond_queue_depth"), 0);
  EXPECT_GT(survivor.metric("fusiond_lease_renewals_total"), 0);
  api.kill(SIGTERM);
  survivor.kill(SIGTERM);
  fs::remove_all(root);
}

}  // namespace
}  // namespace fusion::test
