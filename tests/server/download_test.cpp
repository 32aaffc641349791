// Downloads are streamed from the blob store (BlobStore::open_sized and cpp-httplib's content
// provider), never read whole: a mesh larger than the S3 backend's ranged reads and than the
// HTTP pieces comes back byte-identical with its Content-Length from the directory backend
// and from S3 (s3rver; skipped where it is missing), a Range request gets its slice, and the
// S3 reads are made as the download goes, in the backend's ranges.

#include <gtest/gtest.h>
#include <httplib.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>

#include "server/daemon/jobs.hpp"
#include "server/http/server.hpp"
#include "server/store/s3_blobs.hpp"
#include "tests/server/s3_server.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion {
namespace {

namespace fs = std::filesystem;

class DownloadTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    dir = test::fresh_temp_path("download");
    store::StoreOptions options;
    std::string blobs;
    if (GetParam() == "s3") {
      std::string why;
      test::S3Server* s3 = test::S3Server::shared(&why);
      if (!s3) GTEST_SKIP() << "no S3 server for this test: " << why;
      options.s3 = s3->config("");
      options.s3.read_bytes = 256u << 10;
      blobs = "s3://" + std::string(test::S3Server::kBucket) + "/d" + store::random_hex(8);
    }
    st = store::open_store(dir, "sqlite", blobs, options);
    api = std::make_unique<http::Api>(*st, nullptr, metrics, nullptr, "no GPU in this test");
    api->set_runs_jobs(false);
    http::ServerOptions so;
    so.host = "127.0.0.1";
    so.port = 0;
    server = std::make_unique<http::HttpServer>(*api, so);
    server->bind();
    serving = std::thread([this] { server->serve(); });
    client = std::make_unique<httplib::Client>("127.0.0.1", server->port());
    client->set_read_timeout(30, 0);
  }
  void TearDown() override {
    if (serving.joinable()) {
      server->stop();
      serving.join();
    }
    client.reset();
    server.reset();
    api.reset();
    st.reset();
    fs::remove_all(dir);
  }

  // A mesh job done with `mesh` as its output, as a worker leaves it.
  std::string done_mesh_job(const std::string& mesh) {
    const std::string input = "ply\nformat ascii 1.0\nelement vertex 0\nend_header\n";
    const store::Record rec = st->create_mesh_job(
        "big", {{"format", "ply"}, {"enhance", nlohmann::json::object()}}, input, "ply");
    auto job = st->claim_next();
    EXPECT_TRUE(job && job->id == rec.id);
    st->put_output(store::Kind::Mesh, rec.id, daemon::kMeshOutput, mesh);
    EXPECT_TRUE(st->complete(*job, nlohmann::json::object()));
    return rec.id;
  }

  fs::path dir;
  daemon::Metrics metrics;
  std::unique_ptr<store::Store> st;
  std::unique_ptr<http::Api> api;
  std::unique_ptr<http::HttpServer> server;
  std::thread serving;
  std::unique_ptr<httplib::Client> client;
};

TEST_P(DownloadTest, AMeshLargerThanTheReadsComesBackWholeAndRangesGetTheirSlice) {
  // 3 MiB: twelve of the S3 reads' 256 KiB ranges, 48 of the HTTP pieces' 64 KiB.
  std::string mesh(3u << 20, '\0');
  for (std::size_t i = 0; i < mesh.size(); ++i)
    mesh[i] = static_cast<char>((i * 2654435761u) >> 13);
  const std::string id = done_mesh_job(mesh);
  const std::string path = "/v1/meshes/" + id + "/mesh";
  const auto* s3 = dynamic_cast<const store::S3BlobStore*>(&st->blobs());
  const std::uint64_t before = s3 ? s3->client().attempts() : 0;

  auto res = client->Get(path.c_str());
  ASSERT_TRUE(res) << httplib::to_string(res.error());
  EXPECT_EQ(res->status, 200);
  EXPECT_EQ(res->get_header_value("Content-Length"), std::to_string(mesh.size()));
  EXPECT_EQ(res->get_header_value("Content-Type"), "model/ply");
  EXPECT_EQ(res->body.size(), mesh.size());
  EXPECT_TRUE(res->body == mesh) << "the download differs from the stored mesh";
  // One HEAD, then the ranged GETs: the blob was read in the backend's ranges, not whole.
  if (s3) EXPECT_EQ(s3->client().attempts() - before, 1u + 12u);

  res = client->Get(path.c_str(), {{"Range", "bytes=1000000-1999999"}});
  ASSERT_TRUE(res) << httplib::to_string(res.error());
  EXPECT_EQ(res->status, 206) << res->body.size() << " bytes, Content-Range "
                              << res->get_header_value("Content-Range");
  EXPECT_EQ(res->get_header_value("Content-Range"),
            "bytes 1000000-1999999/" + std::to_string(mesh.size()));
  EXPECT_TRUE(res->body == mesh.substr(1000000, 1000000));

  res = client->Get(path.c_str(), {{"Range", "bytes=-10"}});
  ASSERT_TRUE(res) << httplib::to_string(res.error());
  EXPECT_EQ(res->status, 206);
  EXPECT_EQ(res->body, mesh.substr(mesh.size() - 10));

  // Streamed, not read whole and then sent: with a mesh far larger than the socket buffers, its
  // first bytes arrive while most of its ranges are still unread.
  if (s3) {
    std::string large(24u << 20, '\0');
    for (std::size_t i = 0; i < large.size(); ++i) large[i] = static_cast<char>(i * 31 + (i >> 20));
    const std::string big_id = done_mesh_job(large);
    const std::uint64_t at_start = s3->client().attempts();
    std::uint64_t at_first_bytes = 0;
    std::string got;
    auto streamed = client->Get(("/v1/meshes/" + big_id + "/mesh").c_str(),
                                [&](const char* data, std::size_t n) {
                                  if (got.empty()) {
                                    std::this_thread::sleep_for(std::chrono::milliseconds(300));
                                    at_first_bytes = s3->client().attempts() - at_start;
                                  }
                                  got.append(data, n);
                                  return true;
                                });
    ASSERT_TRUE(streamed) << httplib::to_string(streamed.error());
    EXPECT_TRUE(got == large);
    EXPECT_EQ(s3->client().attempts() - at_start, 1u + 96u);  // a HEAD and 96 ranges of 256 KiB
    EXPECT_LT(at_first_bytes, 1u + 48u) << "the download was read whole before it was sent";
  }

  // Converted formats are made in memory from the mesh; a missing output is a JSON 404 still.
  st->blobs().remove(store::output_key(store::Kind::Mesh, id, daemon::kMeshOutput));
  res = client->Get(path.c_str());
  ASSERT_TRUE(res) << httplib::to_string(res.error());
  EXPECT_EQ(res->status, 404);
  EXPECT_NE(res->body.find("\"error\""), std::string::npos) << res->body;
}

INSTANTIATE_TEST_SUITE_P(Backends, DownloadTest, ::testing::Values("directory", "s3"),
                         [](const auto& info) { return info.param; });

}  // namespace
}  // namespace fusion
