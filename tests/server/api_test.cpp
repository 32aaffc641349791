// The API as plain functions (no sockets, no GPU): every bad input gets the right 4xx with a
// JSON error naming the problem, and leaves the store as it was.

#include <gtest/gtest.h>

#include <filesystem>

#include "server/http/api.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class ApiTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = test::fresh_temp_path("api-test");
    store = std::make_unique<store::Store>(dir);
    api = std::make_unique<Api>(*store, nullptr, metrics, nullptr, "no device in this test");
    k = test::small_intrinsics();
    frames = test::synthetic_scan(1, k);
  }
  void TearDown() override {
    api.reset();
    store.reset();
    fs::remove_all(dir);
  }

  Response call(const std::string& method, const std::string& path, const std::string& body = "",
                const std::string& type = "application/json") {
    Request r;
    r.method = method;
    auto q = path.find('?');
    r.path = path.substr(0, q);
    if (q != std::string::npos) {
      std::string query = path.substr(q + 1);
      std::size_t at = 0;
      while (at <= query.size()) {
        auto amp = query.find('&', at);
        std::string kv = query.substr(at, amp == std::string::npos ? std::string::npos : amp - at);
        auto eq = kv.find('=');
        r.query.emplace(kv.substr(0, eq), eq == std::string::npos ? "" : kv.substr(eq + 1));
        if (amp == std::string::npos) break;
        at = amp + 1;
      }
    }
    r.headers["content-type"] = type;
    r.body = body;
    return api->handle(r);
  }
  Response upload(const std::string& id, std::vector<Part> parts) {
    Request r;
    r.method = "POST";
    r.path = "/v1/scans/" + id + "/frames";
    r.multipart = true;
    r.headers["content-type"] = "multipart/form-data; boundary=x";
    r.parts = std::move(parts);
    return api->handle(r);
  }
  std::string new_scan(const json& extra = {}) {
    Response r = call("POST", "/v1/scans", test::scan_request(k, extra).dump());
    EXPECT_EQ(r.status, 201) << r.body;
    return json::parse(r.body)["id"];
  }
  // Asserts status and error code, and that the body is the JSON error shape.
  static void expect_error(const Response& r, int status, const std::string& code) {
    EXPECT_EQ(r.status, status) << r.body;
    json j = json::parse(r.body, nullptr, false);
    ASSERT_TRUE(j.contains("error")) << r.body;
    EXPECT_EQ(j["error"]["code"], code) << r.body;
    EXPECT_FALSE(j["error"]["message"].get<std::string>().empty());
  }
  std::size_t files_under(const fs::path& p) {
    std::size_t n = 0;
    std::error_code ec;  // no folder yet: blobs create it with their first file
    for (auto it = fs::recursive_directory_iterator(p, ec); !ec && it != fs::end(it); ++it)
      n += it->is_regular_file();
    return n;
  }

  fs::path dir;
  daemon::Metrics metrics;
  std::unique_ptr<store::Store> store;
  std::unique_ptr<Api> api;
  proto::Intrinsics k;
  std::vector<test::UploadFrame> frames;
};

TEST_F(ApiTest, ScanCreationRefusesBadJsonUnknownFieldsAndOutOfRangeValues) {
  expect_error(call("POST", "/v1/scans", "{\"intrinsics\": "), 400, "invalid_json");
  expect_error(call("POST", "/v1/scans", "[1, 2]"), 400, "invalid_field");
  json body = test::scan_request(k);
  body["colour"] = 1;
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "unknown_field");
  body = test::scan_request(k, {{"voxel_size", 0.01}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "unknown_field");
  body = test::scan_request(k, {{"voxel_size_m", -1}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k, {{"voxel_size_m", 0.001}, {"volume_size_m", 4}, {"volume", "dense"}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");  // 4000^3 dense
  body = test::scan_request(k, {{"volume", "sparse"}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k, {{"max_gpu_memory_mb", -1}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k, {{"volume_origin_m", {0, 1}}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  // 16 MiB of GPU memory cannot hold the table of 4 GiB of swapped blocks (64 MiB).
  body = test::scan_request(k, {{"max_gpu_memory_mb", 16}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k, {{"poses", "magic"}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k, {{"enhance", {{"subdivide", 9}}}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k, {{"enhance", {{"smooth", "wobbly"}}}});
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k);
  body.erase("depth_scale");
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body = test::scan_request(k);
  body["intrinsics"]["width"] = "160";
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  expect_error(call("POST", "/v1/scans", test::scan_request(k).dump(), "text/plain"), 415,
               "unsupported_media_type");
  // Nothing was created by any of them.
  Response list = call("GET", "/v1/scans");
  EXPECT_EQ(json::parse(list.body)["scans"].size(), 0u);
}

TEST_F(ApiTest, UploadRefusesFloatUnderflowFarPosesAndHexOrPaddedTimestamps) {
  for (const char* field : {"fx", "fy"}) {
    json body = test::scan_request(k);
    body["intrinsics"][field] = 1e-300;  // positive as a double, 0 as a float
    Response r = call("POST", "/v1/scans", body.dump());
    expect_error(r, 400, "invalid_field");
    EXPECT_NE(r.body.find(std::string("intrinsics.") + field), std::string::npos) << r.body;
  }
  json body = test::scan_request(k);
  body["depth_scale"] = 1e-300;
  expect_error(call("POST", "/v1/scans", body.dump()), 400, "invalid_field");
  body["depth_scale"] = 1e-30;  // small, but a float holds it
  EXPECT_EQ(call("POST", "/v1/scans", body.dump()).status, 201);
  EXPECT_EQ(json::parse(call("GET", "/v1/scans").body)["scans"].size(), 1u);

  const std::string id = new_scan();
  const auto& f = frames[0];
  for (const char* far : {"1e300", "10001", "-20000"}) {
    const std::string pose = std::string("1 0 0 ") + far + " 0 1 0 0 0 0 1 0 0 0 0 1";
    expect_error(upload(id, {{"depth", "d.png", "image/png", f.depth_png}, {"pose", "", "", pose}}),
                 400, "invalid_field");
  }
  for (const char* ts : {"0x10", " 12", "12 ", "1e3 ", "infinity", "nan"})
    expect_error(
        upload(id, {{"depth", "d.png", "image/png", f.depth_png}, {"timestamp", "", "", ts}}), 400,
        "invalid_field");
  EXPECT_EQ(store->get(store::Kind::Scan, id).frames, 0);
  Response ok = upload(id, {{"depth", "d.png", "image/png", f.depth_png},
                            {"timestamp", "", "", "-1.5e3"},
                            {"pose", "", "", "1 0 0 9999 0 1 0 0 0 0 1 0 0 0 0 1"}});
  EXPECT_EQ(ok.status, 202) << ok.body;
  ASSERT_EQ(store->frames(id).size(), 1u);
  EXPECT_DOUBLE_EQ(store->frames(id)[0].timestamp, -1500);
}

TEST_F(ApiTest, BadFramesGetFourHundredsAndTheScanStaysUsable) {
  const std::string id = new_scan();
  const fs::path frames_dir = dir / "scans" / id / "frames";
  const auto& f = frames[0];
  std::string corrupt = f.depth_png;
  corrupt.resize(corrupt.size() / 2);  // truncated
  expect_error(upload(id, {{"depth", "d.png", "image/png", corrupt}}), 400, "invalid_image");
  expect_error(upload(id, {{"depth", "d.png", "image/png", "not a png at all"}}), 400,
               "invalid_image");
  // An 8-bit PNG is not depth.
  expect_error(upload(id, {{"depth", "d.png", "image/png", f.color_png}}), 400, "invalid_image");
  ingest::Image16 small{80, 60, std::vector<std::uint16_t>(80 * 60, 5000)};
  expect_error(upload(id, {{"depth", "d.png", "image/png", ingest::encode_png16(small)}}), 400,
               "wrong_size");
  ingest::Image8 other{80, 60, 3, std::vector<std::uint8_t>(80 * 60 * 3, 7)};
  expect_error(upload(id, {{"depth", "d.png", "image/png", f.depth_png},
                           {"color", "c.png", "image/png", ingest::encode_png(other)}}),
               400, "wrong_size");
  expect_error(upload(id, {{"color", "c.png", "image/png", f.color_png}}), 400, "invalid_field");
  expect_error(upload(id, {{"depth", "d.png", "image/png", f.depth_png}, {"extra", "", "", "1"}}),
               400, "unknown_field");
  expect_error(upload(id, {{"depth", "d.png", "image/png", f.depth_png},
                           {"pose", "", "", "1 0 0 0 0 1 0 0 0 0 1 0"}}),
               400, "invalid_field");
  expect_error(upload(id, {{"depth", "d.png", "image/png", f.depth_png},
                           {"pose", "", "", "2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"}}),
               400, "invalid_field");
  expect_error(
      upload(id, {{"depth", "d.png", "image/png", f.depth_png}, {"timestamp", "", "", "soon"}}),
      400, "invalid_field");
  expect_error(call("POST", "/v1/scans/" + id + "/frames", f.depth_png, "image/png"), 415,
               "unsupported_media_type");
  // None of it was stored.
  EXPECT_EQ(store->get(store::Kind::Scan, id).frames, 0);
  EXPECT_EQ(files_under(frames_dir), 0u);
  // A good frame is still accepted.
  Response ok = upload(id, {{"depth", "d.png", "image/png", f.depth_png},
                            {"color", "c.png", "image/png", f.color_png},
                            {"timestamp", "", "", "12.5"},
                            {"pose", "", "", test::pose_text(f.pose)}});
  EXPECT_EQ(ok.status, 202) << ok.body;
  EXPECT_EQ(json::parse(ok.body)["frames"], 1);
  EXPECT_EQ(files_under(frames_dir), 3u);  // depth, colour, the frame's metadata
  auto stored = store->frames(id);
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_DOUBLE_EQ(stored[0].timestamp, 12.5);
  ASSERT_TRUE(stored[0].pose);
  EXPECT_NEAR((*stored[0].pose)[3], f.pose[3], 1e-5);
}

TEST_F(ApiTest, UnknownAndMalformedIdsAndWrongStates) {
  const std::string missing(32, 'a');
  expect_error(call("GET", "/v1/scans/" + missing), 404, "not_found");
  expect_error(call("GET", "/v1/meshes/" + missing), 404, "not_found");
  expect_error(call("DELETE", "/v1/scans/" + missing), 404, "not_found");
  expect_error(upload(missing, {{"depth", "", "", frames[0].depth_png}}), 404, "not_found");
  // Path traversal and other non-ids never reach the file system.
  for (const std::string bad : {"..", "...", "%2e%2e", "ABCDEF0123456789ABCDEF0123456789",
                                "0123456789abcdef0123456789abcde/"})
    expect_error(call("GET", "/v1/scans/" + bad + "/mesh"), 400, "invalid_id");
  expect_error(call("GET", "/v1/scans/../../etc/passwd"), 400, "invalid_id");
  expect_error(call("GET", "/v2/scans"), 404, "not_found");
  expect_error(call("PUT", "/v1/scans"), 405, "method_not_allowed");
  expect_error(call("GET", "/v1/scans?limit=0"), 400, "invalid_parameter");
  expect_error(call("GET", "/v1/scans?state=sleeping"), 400, "invalid_parameter");
  expect_error(call("GET", "/v1/scans?colour=red"), 400, "unknown_parameter");

  const std::string id = new_scan({{"poses", "given"}});
  expect_error(upload(id, {{"depth", "", "", frames[0].depth_png}}), 400, "invalid_field");
  expect_error(call("POST", "/v1/scans/" + id + "/finish"), 409, "conflict");  // no frames
  expect_error(call("GET", "/v1/scans/" + id + "/mesh"), 409, "not_done");
  ASSERT_EQ(upload(id, {{"depth", "", "", frames[0].depth_png},
                        {"pose", "", "", test::pose_text(frames[0].pose)}})
                .status,
            202);
  Response fin = call("POST", "/v1/scans/" + id + "/finish");
  EXPECT_EQ(fin.status, 202) << fin.body;
  EXPECT_EQ(json::parse(fin.body)["state"], "queued");
  expect_error(upload(id, {{"depth", "", "", frames[0].depth_png},
                           {"pose", "", "", test::pose_text(frames[0].pose)}}),
               409, "conflict");
  EXPECT_EQ(store->get(store::Kind::Scan, id).frames, 1);
  EXPECT_EQ(call("POST", "/v1/scans/" + id + "/cancel").status, 200);
  expect_error(call("POST", "/v1/scans/" + id + "/cancel"), 409, "conflict");
  expect_error(call("GET", "/v1/scans/" + id + "/mesh?format=fbx"), 400, "invalid_parameter");
}

TEST_F(ApiTest, MeshJobsCheckTheirInputBeforeQueueing) {
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  expect_error(call("POST", "/v1/meshes?subdivide=1", "garbage bytes", "application/octet-stream"),
               415, "unsupported_media_type");
  std::string broken = ply;
  broken.replace(broken.find("3 0 1 2"), 7, "3 0 1 9");  // index out of range
  expect_error(call("POST", "/v1/meshes?subdivide=1", broken, "model/ply"), 400, "invalid_mesh");
  expect_error(call("POST", "/v1/meshes", ply, "model/ply"), 400, "invalid_parameter");
  expect_error(call("POST", "/v1/meshes?subdivide=7", ply, "model/ply"), 400, "invalid_field");
  expect_error(call("POST", "/v1/meshes?smooth=sideways", ply, "model/ply"), 400, "invalid_field");
  expect_error(call("POST", "/v1/meshes?wobble=1", ply, "model/ply"), 400, "unknown_parameter");
  EXPECT_EQ(json::parse(call("GET", "/v1/meshes").body)["meshes"].size(), 0u);
  // Sniffed without a Content-Type.
  Response ok = call("POST", "/v1/meshes?subdivide=1&name=tri", ply, "application/octet-stream");
  ASSERT_EQ(ok.status, 201) << ok.body;
  json j = json::parse(ok.body);
  EXPECT_EQ(j["state"], "queued");
  EXPECT_EQ(j["enhance"]["subdivide"], 1);
  EXPECT_EQ(j["name"], "tri");
}

TEST_F(ApiTest, HealthReadinessAndMetrics) {
  EXPECT_EQ(call("GET", "/healthz").status, 200);
  expect_error(call("GET", "/readyz"), 503, "not_ready");  // no GPU context in this test
  new_scan();
  Response m = call("GET", "/metrics");
  EXPECT_EQ(m.status, 200);
  EXPECT_EQ(m.content_type.rfind("text/plain", 0), 0u);
  EXPECT_NE(m.body.find("fusiond_jobs{kind=\"scan\",state=\"receiving\"} 1"), std::string::npos)
      << m.body;
  EXPECT_NE(m.body.find("fusiond_http_requests_total{method=\"POST\",code=\"201\"} 1"),
            std::string::npos);
  EXPECT_NE(m.body.find("fusiond_bytes_stored "), std::string::npos);
  // What an autoscaler reads: the queue over every node, and this node's leases.
  EXPECT_NE(m.body.find("fusiond_queue_depth 0\n"), std::string::npos) << m.body;
  EXPECT_NE(m.body.find("fusiond_jobs_running 0\n"), std::string::npos) << m.body;
  EXPECT_NE(m.body.find("fusiond_lease_renewals_total 0\n"), std::string::npos) << m.body;
  // An api node (runs no jobs) is ready without a GPU: the store is what it needs.
  api->set_runs_jobs(false);
  EXPECT_EQ(call("GET", "/readyz").status, 200);
}

}  // namespace
}  // namespace fusion::http
