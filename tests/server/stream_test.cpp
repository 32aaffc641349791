// The frame-stream route and the token/CORS rules over real loopback HTTP: a whole stream of a
// synthetic scan (raw and PNG depth) reconstructed to a mesh, with its commits grouped; a stream
// cut mid-frame (only whole frames kept, the count in GET); garbage and oversize frames; the
// concurrent-stream cap while polling still works; tokens (401/403) and CORS preflights; and the
// `fusion upload` binary streaming a TUM-style folder to this server (tokens, progress lines, a
// server that is not there).

#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "server/http/server.hpp"
#include "server/http/stream_writer.hpp"
#include "tests/server/loopback.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"
#include "tests/support/gpu_test.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
namespace sw = stream_writer;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

const char* kType = "application/vnd.fusiond.frame-stream";
const std::string kWrite = "write-token-0123456789";
const std::string kRead = "read-token-0123456789ab";

// The stream bytes of frames [0, n): even frames raw depth, odd frames PNG depth, PNG colour.
std::string frames_bytes(const std::vector<test::UploadFrame>& frames, std::size_t n) {
  std::string out;
  for (std::size_t i = 0; i < n; ++i) {
    const auto& f = frames[i];
    if (i % 2 == 0) {
      const auto depth = ingest::read_png16(f.depth_png, "test");
      out += sw::frame("raw", sw::raw_depth(depth.pixels), "png", f.color_png, f.timestamp, f.pose);
    } else {
      out += sw::frame("png", f.depth_png, "png", f.color_png, f.timestamp, f.pose);
    }
  }
  return out;
}

// POSTs `body` chunked, in pieces of `piece` bytes.
httplib::Result post_chunked(httplib::Client& c, const std::string& id, const std::string& body,
                             std::size_t piece = 7000, const httplib::Headers& headers = {}) {
  return c.Post(("/v1/scans/" + id + "/stream").c_str(), headers,
                [&body, piece](std::size_t offset, httplib::DataSink& sink) {
                  if (offset >= body.size()) {
                    sink.done();
                    return true;
                  }
                  sink.write(body.data() + offset, std::min(piece, body.size() - offset));
                  return true;
                },
                kType);
}

// 127.0.0.1:port (0: any free port, for bind()).
sockaddr_in loopback(int port = 0) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  return a;
}

json body_of(const httplib::Result& r) {
  EXPECT_TRUE(r) << httplib::to_string(r.error());
  if (!r) return {};
  json j = json::parse(r->body, nullptr, false);
  EXPECT_FALSE(j.is_discarded()) << r->body;
  return j;
}

// A stream that holds its scan and a stream slot until release(): a client of its own posts the
// stream's first bytes (`first`: the preamble and a frame) at once, and the end marker only once
// released, expecting 200. The destructor releases it too.
class HeldStream {
 public:
  HeldStream(int port, const std::string& id, std::string first)
      : first_(std::move(first)), thread_([this, port, id] { run(port, id); }) {}
  ~HeldStream() { release(); }
  HeldStream(const HeldStream&) = delete;
  HeldStream& operator=(const HeldStream&) = delete;
  // Lets the stream end, and waits for its answer.
  void release() {
    release_ = true;
    if (thread_.joinable()) thread_.join();
  }

 private:
  void run(int port, const std::string& id) {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(30, 0);
    auto r = c.Post(("/v1/scans/" + id + "/stream").c_str(),
                    [this](std::size_t offset, httplib::DataSink& sink) {
                      if (offset == 0) {
                        sink.write(first_.data(), first_.size());
                        return true;
                      }
                      while (!release_) std::this_thread::sleep_for(std::chrono::milliseconds(5));
                      const std::string end = sw::end();
                      sink.write(end.data(), end.size());
                      sink.done();
                      return true;
                    },
                    kType);
    EXPECT_TRUE(r);
    if (r) {
      EXPECT_EQ(r->status, 200) << r->body;
    }
  }

  const std::string first_;
  std::atomic<bool> release_{false};
  std::thread thread_;  // last: it starts once the members above are set
};

class StreamTest : public test::GpuTest, protected test::LoopbackService {
 protected:
  void SetUp() override {
    GpuTest::SetUp();
    open(test::temp_path("stream"), ctx);
    k = test::small_intrinsics();
    options.max_streams = 2;
    options.stream.max_frame_bytes = 1u << 20;
    options.stream.batch_frames = 4;
    options.stream.batch_ms = 60000;
  }
  // Serves with `options` (a test may change them first); with tokens the client writes.
  void start() {
    LoopbackService::start(options);
    if (options.tokens) client->set_bearer_token_auth(kWrite.c_str());
  }
  void TearDown() override {
    stop();
    GpuTest::TearDown();
  }
  std::string create_scan(const json& extra = {{"poses", "given"}}) {
    auto r = client->Post("/v1/scans", test::scan_request(k, extra).dump(), "application/json");
    EXPECT_TRUE(r);
    EXPECT_EQ(r->status, 201) << r->body;
    return json::parse(r->body)["id"];
  }
  std::int64_t frame_count(const std::string& id) {
    auto r = client->Get(("/v1/scans/" + id).c_str());
    return r && r->status == 200 ? json::parse(r->body)["frames"].get<std::int64_t>() : -1;
  }

  ServerOptions options;
  proto::Intrinsics k;
};

TEST_F(StreamTest, WholeStreamIsStoredInGroupCommitsAndReconstructed) {
  start();
  const auto frames = test::synthetic_scan(6, k);
  const std::string id = create_scan();
  std::mutex m;
  std::vector<std::string> steps;
  store->set_step_hook([&](std::string_view s) {
    std::lock_guard lock(m);
    steps.emplace_back(s);
  });
  const json j =
      body_of(post_chunked(*client, id, sw::preamble() + frames_bytes(frames, 6) + sw::end()));
  EXPECT_EQ(j["frames_received"], 6) << j.dump();
  EXPECT_EQ(j["frames"], 6) << j.dump();
  store->set_step_hook({});
  // Batches of 4: two commits for six frames, each after its files were flushed.
  const std::vector<std::string> batch = {"write", "fsync", "fsync-dir", "commit", "committed"};
  std::vector<std::string> want = batch;
  want.insert(want.end(), batch.begin(), batch.end());
  EXPECT_EQ(steps, want);

  auto stored = store->frames(id);
  ASSERT_EQ(stored.size(), 6u);
  for (std::size_t i = 0; i < stored.size(); ++i) {
    EXPECT_EQ(fs::path(stored[i].depth_key).extension(), i % 2 ? ".png" : ".raw") << i;
    EXPECT_NEAR(stored[i].timestamp, frames[i].timestamp, 1e-9);
    ASSERT_TRUE(stored[i].pose);
    for (int e = 0; e < 16; ++e) EXPECT_NEAR((*stored[i].pose)[e], frames[i].pose[e], 1e-12);
  }
  // The raw frame reads back bit-exactly as the depth it came from.
  daemon::StoreFrameSource source(store->blobs(), stored, k, 5000, "room");
  const auto depth0 = ingest::read_png16(frames[0].depth_png, "f0");
  EXPECT_EQ(source.frame(0).depth, depth0.pixels);

  auto fin = client->Post(("/v1/scans/" + id + "/finish").c_str());
  ASSERT_TRUE(fin);
  ASSERT_EQ(fin->status, 202) << fin->body;
  json done;
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(120);) {
    done = json::parse(client->Get(("/v1/scans/" + id).c_str())->body);
    if (done["state"] == "done" || done["state"] == "failed") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_EQ(done["state"], "done") << done.dump();
  auto mesh = client->Get(("/v1/scans/" + id + "/mesh").c_str());
  ASSERT_TRUE(mesh);
  EXPECT_EQ(mesh->status, 200);
  EXPECT_GT(mesh->body.size(), 1000u);
}

TEST_F(StreamTest, CutMidFrameKeepsOnlyWholeFramesAndGetSaysHowMany) {
  start();
  const auto frames = test::synthetic_scan(4, k);
  const std::string id = create_scan();
  const std::string whole = sw::preamble() + frames_bytes(frames, 3);
  const std::string fourth = frames_bytes(std::vector{frames[3]}, 1);
  const std::string body = whole + fourth.substr(0, fourth.size() / 2);
  // The client goes away mid-frame: the provider cancels after sending the bytes above.
  auto r = client->Post(("/v1/scans/" + id + "/stream").c_str(),
                        [&](std::size_t offset, httplib::DataSink& sink) {
                          if (offset >= body.size()) {
                            std::this_thread::sleep_for(std::chrono::milliseconds(100));
                            return false;
                          }
                          sink.write(body.data() + offset, body.size() - offset);
                          return true;
                        },
                        kType);
  EXPECT_FALSE(r);
  std::int64_t n = -1;
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(10);) {
    if ((n = frame_count(id)) == 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_EQ(n, 3);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_EQ(frame_count(id), 3);
  EXPECT_EQ(store->frames(id).size(), 3u);
  // No file of the dropped frame is left behind: 3 x (depth, colour, metadata).
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir / "scans" / id / "frames"))
    files += e.is_regular_file();
  EXPECT_EQ(files, 9u);

  // A body that simply ends without the end marker (connection intact): 400, counts in it.
  auto t = client->Post(("/v1/scans/" + id + "/stream").c_str(), body, kType);
  json j = body_of(t);
  EXPECT_EQ(t->status, 400);
  EXPECT_EQ(j["error"]["code"], "truncated_stream") << j.dump();
  EXPECT_EQ(j["frames_received"], 3);
  EXPECT_EQ(j["frames"], 6);
}

// A stream sent with a Content-Length over the server's body limit (not chunked) is refused
// with 413 from its header, as any other body: not read, then answered 400 truncated_stream.
TEST_F(StreamTest, ContentLengthStreamOverTheBodyLimitIs413AndStoresNothing) {
  options.max_body_bytes = 64u << 10;
  start();
  const auto frames = test::synthetic_scan(4, k);
  const std::string id = create_scan();
  const std::string body = sw::preamble() + frames_bytes(frames, 4) + sw::end();
  ASSERT_GT(body.size(), options.max_body_bytes);
  auto r = client->Post(("/v1/scans/" + id + "/stream").c_str(), body, kType);
  json j = body_of(r);
  EXPECT_EQ(r->status, 413) << j.dump();
  EXPECT_EQ(j["error"]["code"], "payload_too_large") << j.dump();
  EXPECT_EQ(frame_count(id), 0);
  // Under the limit the same route takes a Content-Length stream.
  const std::string small = sw::preamble() + frames_bytes(frames, 1) + sw::end();
  ASSERT_LT(small.size(), options.max_body_bytes);
  r = client->Post(("/v1/scans/" + id + "/stream").c_str(), small, kType);
  EXPECT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(frame_count(id), 1);
}

TEST_F(StreamTest, GarbageAndOversizeFramesAre4xxAndKeepTheWholeFramesBefore) {
  start();
  const auto frames = test::synthetic_scan(2, k);
  const std::string id = create_scan();
  {
    auto r = post_chunked(*client, id, "GARBAGE, NOT A FRAME STREAM AT ALL");
    json j = body_of(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_EQ(j["error"]["code"], "bad_stream");
    EXPECT_EQ(j["frames"], 0);
  }
  {
    // One good frame, then a header that is not JSON.
    std::string bad;
    sw::put_u32(bad, 9);
    bad += "{not json";
    sw::put_u32(bad, 4);
    bad += "abcd";
    sw::put_u32(bad, 0);
    auto r = post_chunked(*client, id, sw::preamble() + frames_bytes(frames, 1) + bad + sw::end());
    json j = body_of(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_EQ(j["error"]["code"], "bad_frame_header") << j.dump();
    EXPECT_EQ(j["frames_received"], 1);
    EXPECT_EQ(frame_count(id), 1);
  }
  {
    // Raw depth of the wrong size, and an unknown header field.
    auto r = post_chunked(
        *client, id,
        sw::preamble() + sw::frame("raw", "abcd", "none", "", 1, frames[0].pose) + sw::end());
    EXPECT_EQ(body_of(r)["error"]["code"], "wrong_size");
    // A depth PNG of another size than the scan's: refused from its header, as wrong_size.
    const ingest::Image16 small{80, 60, std::vector<std::uint16_t>(80 * 60, 5000)};
    auto s = post_chunked(
        *client, id,
        sw::preamble() +
            sw::frame("png", ingest::encode_png16(small), "none", "", 1, frames[0].pose) +
            sw::end());
    json js = body_of(s);
    EXPECT_EQ(js["error"]["code"], "wrong_size") << js.dump();
    EXPECT_NE(js["error"]["message"].get<std::string>().find("image is 80x60, expected"),
              std::string::npos)
        << js.dump();
    std::string h = R"({"depth":"png","colour":"png"})", body = sw::preamble();
    sw::put_u32(body, static_cast<std::uint32_t>(h.size()));
    body += h;
    sw::put_u32(body, 4);
    body += "abcd";
    sw::put_u32(body, 0);
    r = post_chunked(*client, id, body + sw::end());
    json j = body_of(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(j["error"]["message"].get<std::string>().find("colour"), std::string::npos);
  }
  {
    // A depth payload announced at 2 MiB (the limit is 1 MiB): refused from its length.
    std::string body = sw::preamble(), h = R"({"depth":"raw"})";
    sw::put_u32(body, static_cast<std::uint32_t>(h.size()));
    body += h;
    sw::put_u32(body, 2u << 20);
    body += std::string(1000, 'x');
    auto r = post_chunked(*client, id, body);
    json j = body_of(r);
    EXPECT_EQ(r->status, 413);
    EXPECT_EQ(j["error"]["code"], "frame_too_large");
  }
  {
    auto r = client->Post(("/v1/scans/" + id + "/stream").c_str(), sw::preamble() + sw::end(),
                          "text/plain");
    EXPECT_EQ(body_of(r)["error"]["code"], "unsupported_media_type");
    EXPECT_EQ(r->status, 415);
  }
  EXPECT_EQ(frame_count(id), 1);
  // Streams need a receiving scan.
  auto r = post_chunked(*client, "0123456789abcdef0123456789abcdef", sw::preamble() + sw::end());
  EXPECT_EQ(r->status, 404);
  auto fin = client->Post(("/v1/scans/" + id + "/finish").c_str());
  r = post_chunked(*client, id, sw::preamble() + frames_bytes(frames, 1) + sw::end());
  EXPECT_EQ(r->status, 409) << r->body;
  EXPECT_EQ(client->Post(("/v1/scans/" + id + "/cancel").c_str())->status, 200);
}

TEST_F(StreamTest, StreamsBeyondTheCapGet503WhilePollingGoesOn) {
  options.max_streams = 1;
  options.stream.batch_frames = 1;
  start();
  const auto frames = test::synthetic_scan(2, k);
  const std::string id = create_scan();
  HeldStream holder(server->port(), id, sw::preamble() + frames_bytes(frames, 1));
  // Once the first frame is committed the stream surely holds its slot.
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(10);) {
    if (frame_count(id) == 1) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(frame_count(id), 1);
  auto r = post_chunked(*client, id, sw::preamble() + frames_bytes(frames, 1) + sw::end());
  json j = body_of(r);
  EXPECT_EQ(r->status, 503);
  EXPECT_EQ(j["error"]["code"], "too_many_streams");
  EXPECT_EQ(r->get_header_value("Retry-After"), "1");
  // Polls are answered meanwhile, quickly.
  for (int i = 0; i < 20; ++i) {
    const auto t = Clock::now();
    EXPECT_EQ(frame_count(id), 1);
    EXPECT_LT(std::chrono::duration<double>(Clock::now() - t).count(), 1.0);
  }
  holder.release();
  // The slot is free again.
  r = post_chunked(*client, id, sw::preamble() + frames_bytes(frames, 1) + sw::end());
  EXPECT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(frame_count(id), 2);
}

// One stream per scan at a time (409 stream_active, GET says "streaming"), and a stream that
// names the wrong first frame is refused with the scan's count, storing nothing: what lets a
// client resume after a break without storing a frame twice.
TEST_F(StreamTest, OneStreamPerScanAndTheFirstFrameHeaderGuardsResumes) {
  options.stream.batch_frames = 1;
  start();
  const auto frames = test::synthetic_scan(3, k);
  const std::string id = create_scan();
  auto streaming = [&] {
    auto r = client->Get(("/v1/scans/" + id).c_str());
    return r && r->status == 200 && json::parse(r->body).value("streaming", false);
  };
  EXPECT_FALSE(streaming());
  HeldStream holder(server->port(), id, sw::preamble() + frames_bytes(frames, 1));
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(10);) {
    if (frame_count(id) == 1) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(frame_count(id), 1);
  EXPECT_TRUE(streaming());
  auto r = post_chunked(*client, id, sw::preamble() + frames_bytes(frames, 1) + sw::end());
  json j = body_of(r);
  EXPECT_EQ(r->status, 409);
  EXPECT_EQ(j["error"]["code"], "stream_active") << j.dump();
  holder.release();
  EXPECT_FALSE(streaming());
  EXPECT_EQ(frame_count(id), 1);

  const std::string next =
      sw::preamble() + frames_bytes(frames, 2).substr(frames_bytes(frames, 1).size()) + sw::end();
  // Resuming from frame 0 when the scan holds 1: refused with the count, nothing stored.
  r = post_chunked(*client, id, next, 7000, {{"Fusiond-First-Frame", "0"}});
  j = body_of(r);
  EXPECT_EQ(r->status, 409);
  EXPECT_EQ(j["error"]["code"], "frame_count_mismatch") << j.dump();
  EXPECT_EQ(j["frames"], 1);
  EXPECT_EQ(j["frames_received"], 0);
  r = post_chunked(*client, id, next, 7000, {{"Fusiond-First-Frame", "1x"}});
  j = body_of(r);
  EXPECT_EQ(r->status, 400);
  EXPECT_EQ(j["error"]["code"], "bad_header") << j.dump();
  EXPECT_EQ(frame_count(id), 1);
  r = post_chunked(*client, id, next, 7000, {{"Fusiond-First-Frame", "1"}});
  j = body_of(r);
  EXPECT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(j["frames"], 2);
  EXPECT_EQ(store->frames(id).size(), 2u);
}

TEST_F(StreamTest, TokensGateReadsAndWritesAndCorsAnswersPreflights) {
  options.tokens = std::make_shared<Tokens>(
      Tokens::parse("# fusiond tokens\nwrite " + kWrite + "\nread " + kRead + "\n", "tokens"));
  options.cors_origins = {"http://dash.example"};
  start();
  httplib::Client anon("127.0.0.1", server->port()), reader("127.0.0.1", server->port()),
      wrong("127.0.0.1", server->port());
  reader.set_bearer_token_auth(kRead.c_str());
  wrong.set_bearer_token_auth("not-a-known-token-at-all");
  auto expect_error = [](const httplib::Result& r, int status, const std::string& code) {
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, status) << r->body;
    EXPECT_EQ(json::parse(r->body)["error"]["code"], code);
  };
  EXPECT_EQ(anon.Get("/healthz")->status, 200);
  auto r = anon.Get("/v1/scans");
  expect_error(r, 401, "unauthorized");
  EXPECT_NE(r->get_header_value("WWW-Authenticate").find("Bearer"), std::string::npos);
  expect_error(wrong.Get("/v1/scans"), 401, "invalid_token");
  expect_error(anon.Get("/metrics"), 401, "unauthorized");
  expect_error(anon.Get("//v1/scans"), 401, "unauthorized");  // routed as /v1/scans
  EXPECT_EQ(anon.Get("/readyz")->status, 200);
  EXPECT_EQ(reader.Get("/v1/scans")->status, 200);
  const std::string body = test::scan_request(k).dump();
  expect_error(anon.Post("/v1/scans", body, "application/json"), 401, "unauthorized");
  expect_error(reader.Post("/v1/scans", body, "application/json"), 403, "forbidden");
  const std::string id = create_scan();  // the write token
  EXPECT_EQ(reader.Get(("/v1/scans/" + id).c_str())->status, 200);
  // Reads may carry the token as access_token (what a dashboard's <img> and links can do); it is
  // not a query parameter the routes see, and writes still need the header.
  EXPECT_EQ(anon.Get(("/v1/scans/" + id + "?access_token=" + kRead).c_str())->status, 200);
  EXPECT_EQ(anon.Get(("/v1/scans?limit=5&access_token=" + kRead).c_str())->status, 200);
  expect_error(anon.Get(("/v1/scans/" + id + "?access_token=nope-not-a-token").c_str()), 401,
               "invalid_token");
  expect_error(anon.Post(("/v1/scans/" + id + "/finish?access_token=" + kWrite).c_str()), 401,
               "unauthorized");
  expect_error(
      reader.Post(("/v1/scans/" + id + "/stream").c_str(), sw::preamble() + sw::end(), kType), 403,
      "forbidden");
  expect_error(
      anon.Post(("/v1/scans/" + id + "/stream").c_str(), sw::preamble() + sw::end(), kType), 401,
      "unauthorized");
  expect_error(reader.Delete(("/v1/scans/" + id).c_str()), 403, "forbidden");
  expect_error(reader.Post(("/v1/scans/" + id + "/finish").c_str()), 403, "forbidden");
  EXPECT_EQ(frame_count(id), 0);
  auto s = client->Post(("/v1/scans/" + id + "/stream").c_str(), sw::preamble() + sw::end(), kType);
  EXPECT_EQ(s->status, 200) << s->body;
  EXPECT_EQ(client->Delete(("/v1/scans/" + id).c_str())->status, 204);

  // CORS: a preflight from the allowed origin, and none for another.
  httplib::Headers pre = {{"Origin", "http://dash.example"},
                          {"Access-Control-Request-Method", "POST"},
                          {"Access-Control-Request-Headers", "authorization"}};
  auto o = anon.Options("/v1/scans", pre);
  ASSERT_TRUE(o);
  EXPECT_EQ(o->status, 204);
  EXPECT_EQ(o->get_header_value("Access-Control-Allow-Origin"), "http://dash.example");
  EXPECT_NE(o->get_header_value("Access-Control-Allow-Headers").find("Authorization"),
            std::string::npos);
  auto g = reader.Get("/v1/scans", {{"Origin", "http://dash.example"}});
  EXPECT_EQ(g->get_header_value("Access-Control-Allow-Origin"), "http://dash.example");
  g = reader.Get("/v1/scans", {{"Origin", "http://evil.example"}});
  EXPECT_FALSE(g->has_header("Access-Control-Allow-Origin"));
}

// A TUM-style folder of the synthetic frames (rgb.txt, depth.txt, PNGs; no ground truth).
void write_tum(const fs::path& d, const std::vector<test::UploadFrame>& frames) {
  fs::create_directories(d / "rgb");
  fs::create_directories(d / "depth");
  std::ofstream rgb(d / "rgb.txt"), depth(d / "depth.txt");
  rgb << "# color images\n# file: 'synthetic'\n# timestamp filename\n";
  depth << "# depth maps\n# file: 'synthetic'\n# timestamp filename\n";
  for (std::size_t i = 0; i < frames.size(); ++i) {
    char t[32];
    std::snprintf(t, sizeof t, "%.6f", 1000 + 0.1 * static_cast<double>(i));
    std::ofstream(d / "rgb" / (std::string(t) + ".png"), std::ios::binary) << frames[i].color_png;
    std::ofstream(d / "depth" / (std::string(t) + ".png"), std::ios::binary) << frames[i].depth_png;
    rgb << t << " rgb/" << t << ".png\n";
    depth << t << " depth/" << t << ".png\n";
  }
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TEST_F(StreamTest, FusionUploadStreamsATumFolderAndDownloadsTheEnhancedMesh) {
  options.tokens = std::make_shared<Tokens>(
      Tokens::parse("write " + kWrite + "\nread " + kRead + "\n", "tokens"));
  start();
  const fs::path tum = dir.string() + "-tum";
  fs::remove_all(tum);
  write_tum(tum, test::synthetic_scan(5, k));
  const fs::path out = tum / "room.ply";
  const std::string base = std::string(FUSION_BINARY) + " upload " + tum.string() +
                           " --intrinsics 131.25,131.25,79.5,59.5 --voxel-size 0.025" +
                           " --volume-size 1.6 --timeout 120 --rate 10";
  const std::string url = " --server http://127.0.0.1:" + std::to_string(server->port());
  // A read-only token cannot create the scan: a clear failure, exit status 1.
  const int rc0 = std::system((base + url + " --token " + kRead + " -o " + out.string() + " 2>" +
                               (tum / "stderr0").string())
                                  .c_str());
  EXPECT_TRUE(WIFEXITED(rc0) && WEXITSTATUS(rc0) == 1) << rc0;
  EXPECT_NE(slurp(tum / "stderr0").find("needs a write token"), std::string::npos)
      << slurp(tum / "stderr0");
  const std::string cmd = "FUSIOND_TOKEN=" + kWrite + " " + base + url + " -o " + out.string() +
                          " >" + (tum / "stdout").string() + " 2>" + (tum / "stderr").string();
  const int rc = std::system(cmd.c_str());
  const std::string err = slurp(tum / "stderr");
  ASSERT_EQ(rc, 0) << err;
  const json summary = json::parse(slurp(tum / "stdout"));
  EXPECT_EQ(summary["frames"], 5);
  // Paced at 10 frames/s: the five frames took at least 0.4 s, and the summary says how much
  // the server had fused when the stream ended and how long the job took after finish.
  EXPECT_GE(summary["stream_s"].get<double>(), 0.4) << summary.dump();
  EXPECT_GE(summary["fused_at_finish"].get<int>(), 0) << summary.dump();
  EXPECT_LE(summary["fused_at_finish"].get<int>(), 5) << summary.dump();
  EXPECT_GT(summary["finish_to_done_s"].get<double>(), 0) << summary.dump();
  EXPECT_TRUE(summary["live"]["fused_live"].is_boolean()) << summary.dump();
  const std::string id = summary["id"];
  EXPECT_EQ(store->frames(id).size(), 5u);
  // The enhanced mesh, as the server has it.
  auto mesh = client->Get(("/v1/scans/" + id + "/mesh?variant=enhanced").c_str());
  ASSERT_TRUE(mesh);
  EXPECT_EQ(slurp(out), mesh->body);
  EXPECT_GT(mesh->body.size(), 1000u);
  // Not a terminal: a line per 10% of the upload and of the job.
  auto count = [&](const std::string& s) {
    std::size_t n = 0;
    for (auto p = err.find(s); p != std::string::npos; p = err.find(s, p + 1)) ++n;
    return n;
  };
  EXPECT_EQ(count("\nupload: "), 10u) << err;
  EXPECT_NE(err.find("upload: 100% 5/5 sent"), std::string::npos) << err;
  EXPECT_NE(err.find("reconstruct: 100%"), std::string::npos) << err;

  // A server that is not there: a clear failure, exit status 1.
  // A port nobody listens on: bound (never listened) and closed again.
  int port = 0;
  {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a = loopback();
    socklen_t len = sizeof a;
    ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    ASSERT_EQ(::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len), 0);
    port = ntohs(a.sin_port);
    ::close(fd);
  }
  const std::string gone = base + " --server http://127.0.0.1:" + std::to_string(port) + " -o " +
                           out.string() + " 2>" + (tum / "stderr2").string();
  const int rc2 = std::system(gone.c_str());
  EXPECT_TRUE(WIFEXITED(rc2) && WEXITSTATUS(rc2) == 1) << rc2;
  EXPECT_NE(slurp(tum / "stderr2").find("went away"), std::string::npos) << slurp(tum / "stderr2");
  fs::remove_all(tum);
}

// A loopback TCP relay to the server that breaks the first frame-stream connection once it has
// relayed `cut_after` bytes of it from the client (both sides closed, as a dropped network
// would); every other connection passes through untouched.
class CuttingProxy {
 public:
  CuttingProxy(int upstream_port, std::size_t cut_after)
      : upstream_port_(upstream_port), cut_after_(cut_after) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a = loopback();
    socklen_t len = sizeof a;
    if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
        ::listen(listen_fd_, 16) != 0 ||
        ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&a), &len) != 0)
      throw std::runtime_error("proxy: cannot listen");
    port_ = ntohs(a.sin_port);
    acceptor_ = std::thread([this] { accept_loop(); });
  }
  ~CuttingProxy() {
    stop_ = true;
    acceptor_.join();
    for (auto& t : relays_) t.join();
    ::close(listen_fd_);
  }
  int port() const { return port_; }
  int cuts() const { return cuts_; }

 private:
  void accept_loop() {
    while (!stop_) {
      pollfd p{listen_fd_, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const int fd = ::accept(listen_fd_, nullptr, nullptr);
      if (fd >= 0) relays_.emplace_back([this, fd] { relay(fd); });
    }
  }
  void relay(int down) {
    const int up = ::socket(AF_INET, SOCK_STREAM, 0);
    const sockaddr_in a = loopback(upstream_port_);
    if (::connect(up, reinterpret_cast<const sockaddr*>(&a), sizeof a) != 0) {
      ::close(up), ::close(down);
      return;
    }
    bool first = true, cutting = false;
    std::size_t relayed = 0;
    char buf[16384];
    while (!stop_) {
      pollfd p[2] = {{down, POLLIN, 0}, {up, POLLIN, 0}};
      if (::poll(p, 2, 50) <= 0) continue;
      bool closed = false;
      for (int side = 0; side < 2 && !closed; ++side) {
        if (!(p[side].revents & (POLLIN | POLLHUP | POLLERR))) continue;
        ssize_t n = ::recv(p[side].fd, buf, sizeof buf, 0);
        if (n <= 0) {
          closed = true;
          break;
        }
        if (side == 0) {
          if (first) {
            const std::string line(buf, static_cast<std::size_t>(n));
            cutting = !cut_done_ && line.rfind("POST /v1/scans/", 0) == 0 &&
                      line.substr(0, line.find('\r')).find("/stream ") != std::string::npos;
            first = false;
          }
          if (cutting && relayed + static_cast<std::size_t>(n) >= cut_after_) {
            n = static_cast<ssize_t>(cut_after_ - relayed);
            (void)::send(up, buf, static_cast<std::size_t>(n), MSG_NOSIGNAL);
            cut_done_ = true;
            ++cuts_;
            closed = true;
            break;
          }
          relayed += static_cast<std::size_t>(n);
        }
        (void)::send(p[1 - side].fd, buf, static_cast<std::size_t>(n), MSG_NOSIGNAL);
      }
      if (closed) break;
    }
    ::close(up), ::close(down);
  }

  int upstream_port_;
  std::size_t cut_after_;
  int listen_fd_ = -1, port_ = 0;
  std::atomic<bool> stop_{false}, cut_done_{false};
  std::atomic<int> cuts_{0};
  std::thread acceptor_;
  std::vector<std::thread> relays_;  // only the acceptor adds to it, joined after it
};

// The connection breaks mid-stream: `fusion upload` asks the server how many frames it kept and
// streams the rest; the scan ends with every frame exactly once, in order. Cut about three and
// a half frames in (the server keeps 3), and cut before the first frame is whole (it keeps
// none: the client retries from frame 0, as it must when a refusal reaches it as a broken
// write).
TEST_F(StreamTest, FusionUploadResumesAfterTheStreamBreaks) {
  start();
  const fs::path tum = dir.string() + "-tum";
  fs::remove_all(tum);
  const auto frames = test::synthetic_scan(8, k);
  write_tum(tum, frames);
  // Bytes of the request before the frames: HTTP headers (about 400), the preamble.
  const std::size_t head = 400 + 8;
  std::size_t three_and_a_half = head;
  for (int i = 0; i < 3; ++i)
    three_and_a_half +=
        sw::frame("png", frames[i].depth_png, "png", frames[i].color_png, 0, std::nullopt).size();
  three_and_a_half += frames[3].depth_png.size() / 2;
  for (const auto& [cut, said] : {std::pair{three_and_a_half, std::string("resuming")},
                                  std::pair{head + frames[0].depth_png.size() / 2,
                                            std::string("before a frame was stored; retrying")}}) {
    SCOPED_TRACE("cut after " + std::to_string(cut) + " bytes");
    CuttingProxy proxy(server->port(), cut);
    const fs::path out = tum / "room.ply";
    const std::string cmd = std::string(FUSION_BINARY) + " upload " + tum.string() +
                            " --intrinsics 131.25,131.25,79.5,59.5 --voxel-size 0.025" +
                            " --volume-size 1.6 --no-enhance --timeout 120 --server " +
                            "http://127.0.0.1:" + std::to_string(proxy.port()) + " -o " +
                            out.string() + " >" + (tum / "stdout").string() + " 2>" +
                            (tum / "stderr").string();
    const int rc = std::system(cmd.c_str());
    const std::string err = slurp(tum / "stderr");
    ASSERT_EQ(rc, 0) << err;
    EXPECT_EQ(proxy.cuts(), 1);
    EXPECT_NE(err.find("the stream broke"), std::string::npos) << err;
    EXPECT_NE(err.find(said), std::string::npos) << err;
    if (const auto at = err.find("fusion upload: the stream broke"); at != std::string::npos)
      std::printf("%s\n", err.substr(at, err.find('\n', at) - at).c_str());
    const json summary = json::parse(slurp(tum / "stdout"));
    EXPECT_EQ(summary["frames"], 8);
    const auto stored = store->frames(summary["id"]);
    ASSERT_EQ(stored.size(), 8u);
    for (std::size_t i = 0; i < stored.size(); ++i)
      EXPECT_NEAR(stored[i].timestamp, 1000 + 0.1 * static_cast<double>(i), 1e-6) << i;
    EXPECT_GT(fs::file_size(out), 1000u);
    fs::remove(out);
  }
  fs::remove_all(tum);
}

TEST(Tokens, FilesAreCheckedLineByLine) {
  const Tokens t = Tokens::parse("write " + kWrite + "\r\n\n  # comment\nread " + kRead, "f");
  EXPECT_EQ(t.size(), 2u);
  EXPECT_EQ(t.find(kWrite), Access::Write);
  EXPECT_EQ(t.find(kRead), Access::Read);
  EXPECT_FALSE(t.find("write"));
  EXPECT_THROW(Tokens::parse("admin " + kWrite, "f"), std::invalid_argument);
  EXPECT_THROW(Tokens::parse("write short", "f"), std::invalid_argument);
  EXPECT_THROW(Tokens::parse("write " + kWrite + " extra", "f"), std::invalid_argument);
  EXPECT_THROW(Tokens::parse("# nothing\n", "f"), std::invalid_argument);
  EXPECT_THROW(Tokens::parse("write " + kWrite + "\nread " + kWrite, "f"), std::invalid_argument);
  EXPECT_THROW(Tokens::load("/nonexistent/tokens"), std::invalid_argument);
  EXPECT_TRUE(is_loopback("127.0.0.1"));
  EXPECT_TRUE(is_loopback("localhost"));
  EXPECT_FALSE(is_loopback("0.0.0.0"));
}

}  // namespace
}  // namespace fusion::http
