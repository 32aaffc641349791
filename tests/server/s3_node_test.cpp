// fusiond with its blobs in an S3 bucket (s3rver on loopback; SQLite records in --data): a
// scan's frames arrive over HTTP, it is finished, reconstructed on the GPU (lavapipe here) and
// its mesh downloads. s3rver is stopped for a few seconds in the middle of the upload: frames
// posted then get 503 (after the bounded retries) and nothing of them is stored; once it is
// back the same frames are accepted, and the scan holds each acknowledged frame once.

#include <gtest/gtest.h>
#include <httplib.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "mesh/io.hpp"
#include "server/store/s3_blobs.hpp"
#include "server/store/types.hpp"
#include "tests/server/fusiond_node.hpp"
#include "tests/server/s3_server.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::test {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

httplib::Result post_frame(httplib::Client& c, const std::string& id, const UploadFrame& f) {
  httplib::MultipartFormDataItems items = {{"depth", f.depth_png, "depth.png", "image/png"},
                                           {"color", f.color_png, "color.png", "image/png"},
                                           {"timestamp", std::to_string(f.timestamp), "", ""}};
  return c.Post(("/v1/scans/" + id + "/frames").c_str(), items);
}

TEST(S3Node, AScanThroughAnS3BucketReconstructsAndUploadsOutliveAnOutageWith503) {
  std::string why;
  S3Server* s3 = S3Server::shared(&why);
  if (!s3) GTEST_SKIP() << "no S3 server for this test: " << why;
  const fs::path root = fresh_temp_path("s3node");
  const std::string prefix = "e2e" + store::random_hex(6);
  Node node(root / "node", {"--blobs", "s3://" + std::string(S3Server::kBucket) + "/" + prefix,
                            "--s3-endpoint", s3->endpoint(), "--s3-access-key", "S3RVER",
                            "--s3-secret-key", "S3RVER", "--s3-retry-s", "1"});
  ASSERT_NO_FATAL_FAILURE(node.start());
  httplib::Client c("127.0.0.1", node.port());
  c.set_read_timeout(60, 0);
  auto ready = c.Get("/readyz");
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200) << ready->body;

  const proto::Intrinsics k = small_intrinsics();
  constexpr int kFrames = 24;
  const auto frames = synthetic_scan(kFrames, k);
  auto r = c.Post("/v1/scans", scan_request(k).dump(), "application/json");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string id = json::parse(r->body)["id"];
  int acknowledged = 0;
  for (int i = 0; i < kFrames; ++i) {
    if (i == kFrames / 2) {
      s3->stop();
      auto down = post_frame(c, id, frames[i]);
      ASSERT_TRUE(down);
      EXPECT_EQ(down->status, 503) << down->body;
      EXPECT_NE(down->body.find("s3"), std::string::npos) << down->body;
      auto not_ready = c.Get("/readyz");
      EXPECT_EQ(not_ready->status, 503) << not_ready->body;
      std::this_thread::sleep_for(std::chrono::seconds(2));
      ASSERT_EQ(s3->start(), "");
    }
    auto fr = post_frame(c, id, frames[i]);
    ASSERT_TRUE(fr);
    ASSERT_EQ(fr->status, 202) << fr->body;
    ++acknowledged;
  }
  ASSERT_EQ(c.Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
  json done;
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(240);) {
    auto s = c.Get(("/v1/scans/" + id).c_str());
    if (s && s->status == 200) {
      done = json::parse(s->body);
      if (done["state"] == "done" || done["state"] == "failed") break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_EQ(done["state"], "done") << done.dump() << node.read_log();
  EXPECT_EQ(done["frames"], acknowledged);
  EXPECT_EQ(done["stats"]["frames"]["integrated"], acknowledged) << done.dump() << node.read_log();
  auto mesh = c.Get(("/v1/scans/" + id + "/mesh").c_str());
  ASSERT_EQ(mesh->status, 200);
  EXPECT_GT(mesh::read_mesh(mesh->body, mesh::Format::Ply, "mesh").mesh.faces.size(), 500u);

  // The frames and the mesh are in the bucket, none of them twice.
  store::S3BlobStore blobs(s3->config(prefix + "/"));
  const auto keys = blobs.list(store::record_prefix(store::Kind::Scan, id));
  int depth = 0;
  for (const auto& key : keys) depth += key.find(".depth.") != std::string::npos;
  EXPECT_EQ(depth, acknowledged);
  node.kill(SIGTERM);
  fs::remove_all(root);
}

}  // namespace
}  // namespace fusion::test
