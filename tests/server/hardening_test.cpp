// fusiond against hostile clients, over real loopback sockets: chunked bodies over the limit and
// unauthenticated bodies refused before they are read, header caps (431), form-encoded bodies
// (415 naming the types that work), invalid UTF-8 answered 400 and counted, slow headers and
// bodies cut (408), the connection cap (503), 300 slowloris sockets while /healthz answers and an
// upload succeeds, and a trickling frame stream cut so its slot and claim are free again.

#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <httplib.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <fstream>
#include <thread>

#include "mesh/io.hpp"
#include "server/http/connection.hpp"
#include "server/http/limits.hpp"
#include "server/http/server.hpp"
#include "server/http/stream_writer.hpp"
#include "tests/server/loopback.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::http {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// A plain TCP client of 127.0.0.1:port that sends what it is given and reads the answer. `from`
// is the client's own address: any of 127.0.0.0/8 is loopback on Linux, so one test can be
// several clients at several addresses.
class Raw {
 public:
  explicit Raw(int port, const char* from = nullptr) : fd_(::socket(AF_INET, SOCK_STREAM, 0)) {
    if (from) {
      sockaddr_in self{};
      self.sin_family = AF_INET;
      ::inet_pton(AF_INET, from, &self.sin_addr);
      if (::bind(fd_, reinterpret_cast<sockaddr*>(&self), sizeof self) != 0) return;
    }
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  }
  ~Raw() { ::close(fd_); }
  Raw(const Raw&) = delete;
  Raw& operator=(const Raw&) = delete;
  bool connected() const { return connected_; }
  // Sends all of `s`; false once the server closed or reset the connection.
  bool send(const std::string& s) {
    std::size_t off = 0;
    while (off < s.size()) {
      const ssize_t n = ::send(fd_, s.data() + off, s.size() - off, MSG_NOSIGNAL);
      if (n <= 0) return false;
      off += static_cast<std::size_t>(n);
    }
    return true;
  }
  // Whether an answer (or the close) is waiting.
  bool readable(int ms = 0) {
    pollfd p{fd_, POLLIN, 0};
    return ::poll(&p, 1, ms) > 0;
  }
  // Reads until the server closes or `timeout_s` passes; the status of the answer (0: none).
  int answer(double timeout_s, std::string* body = nullptr) {
    std::string got;
    const auto t0 = Clock::now();
    char buf[8192];
    while (since(t0) < timeout_s && readable(50)) {
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) break;
      got.append(buf, static_cast<std::size_t>(n));
      const auto head_end = got.find("\r\n\r\n");
      const auto cl = got.find("Content-Length: ");
      if (head_end != std::string::npos && cl != std::string::npos && cl < head_end &&
          got.size() >= head_end + 4 + std::stoul(got.substr(cl + 16)))
        break;
    }
    if (got.rfind("HTTP/1.1 ", 0) != 0) return 0;
    if (body) *body = got.substr(std::min(got.size(), got.find("\r\n\r\n") + 4));
    return std::stoi(got.substr(9, 3));
  }

 private:
  int fd_;
  bool connected_ = false;
};

std::string code_of(const std::string& body) {
  const json j = json::parse(body, nullptr, false);
  return j.is_object() && j.contains("error") ? j["error"]["code"].get<std::string>() : "";
}

// The count of answered requests with `code` in /metrics (all methods).
long answered(httplib::Client& c, int code) {
  auto r = c.Get("/metrics");
  if (!r) return -1;
  long n = 0;
  const std::string key = "code=\"" + std::to_string(code) + "\"} ";
  for (std::size_t at = r->body.find(key); at != std::string::npos; at = r->body.find(key, at + 1))
    n += std::stol(r->body.substr(at + key.size()));
  return n;
}

// A cut expected after 1 s: not before, and not much after (polls wake at least every 0.25 s; the
// machine may be busy with builds).
void expect_about_1s(double seconds) {
  EXPECT_GE(seconds, 0.95);
  EXPECT_LT(seconds, 3.0);
}

long rss_kib() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

TEST(RateGuard, CutsAtTheDeadlineWhenIdleAndBelowTheMinimumRate) {
  using namespace std::chrono_literals;
  const auto t0 = Clock::now();
  RateGuard g;
  g.start({.deadline_s = 10, .idle_s = 3, .min_bytes_per_s = 100, .window_s = 2}, t0);
  g.add(250, t0 + 1s);
  EXPECT_EQ(g.check(t0 + 1900ms), RateGuard::Verdict::Ok);
  EXPECT_NEAR(g.wait_s(t0 + 1900ms), 0.1, 1e-6);        // the window ends first
  EXPECT_EQ(g.check(t0 + 2s), RateGuard::Verdict::Ok);  // 250 >= 200: a new window
  g.add(150, t0 + 3s);
  EXPECT_EQ(g.check(t0 + 4s), RateGuard::Verdict::TooSlow);  // 150 < 200 in [2 s, 4 s)
  RateGuard idle;
  idle.start({.deadline_s = 0, .idle_s = 3, .min_bytes_per_s = 0, .window_s = 2}, t0);
  idle.add(1, t0 + 1s);
  EXPECT_EQ(idle.check(t0 + 3900ms), RateGuard::Verdict::Ok);
  EXPECT_EQ(idle.check(t0 + 4s), RateGuard::Verdict::Idle);
  RateGuard late;
  late.start({.deadline_s = 5, .idle_s = 0, .min_bytes_per_s = 0, .window_s = 2}, t0);
  EXPECT_NEAR(late.wait_s(t0 + 1s), 4.0, 1e-6);
  EXPECT_EQ(late.check(t0 + 5s), RateGuard::Verdict::Deadline);
  EXPECT_EQ(late.describe(RateGuard::Verdict::Deadline), "the request took longer than 5 s");
}

TEST(ConnectionThreads, OneThreadPerBusyJobUpToTheCapAndABurstsThreadsGoAgain) {
  using namespace std::chrono_literals;
  ConnectionThreads pool(32, 4, 200ms);
  std::mutex m;
  std::condition_variable cv;
  bool release = false;
  std::atomic<int> started{0}, done{0};
  for (int i = 0; i < 40; ++i)
    pool.enqueue([&] {
      ++started;
      std::unique_lock<std::mutex> lock(m);
      cv.wait(lock, [&] { return release; });
      ++done;
    });
  for (int i = 0; i < 100 && started < 32; ++i) std::this_thread::sleep_for(10ms);
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(started.load(), 32);  // the cap; the other 8 wait for a thread
  EXPECT_EQ(pool.threads(), 32u);
  {
    std::lock_guard<std::mutex> lock(m);
    release = true;
  }
  cv.notify_all();
  for (int i = 0; i < 100 && done < 40; ++i) std::this_thread::sleep_for(10ms);
  EXPECT_EQ(done.load(), 40);
  std::this_thread::sleep_for(600ms);  // past the linger: all but 4 idle threads end
  EXPECT_EQ(pool.threads(), 4u);
  pool.shutdown();
  EXPECT_EQ(pool.threads(), 0u);
}

class HardeningTest : public test::GpuTest, protected test::LoopbackService {
 protected:
  void SetUp() override {
    GpuTest::SetUp();
    // The HTTP layer under hostile clients, without live fusion of the uploads: on lavapipe that
    // would take both cores away from the sockets being measured (bench_live measures it).
    daemon::LiveFusionOptions no_live;
    no_live.enabled = false;
    open(test::temp_path("hardening"), ctx, no_live);
    options.max_body_bytes = 1u << 20;
    k = test::small_intrinsics();
  }
  void start() { LoopbackService::start(options); }
  void TearDown() override {
    stop();
    GpuTest::TearDown();
  }
  int port() const { return server->port(); }
  std::string create_scan() {
    auto r = client->Post("/v1/scans", test::scan_request(k).dump(), "application/json");
    EXPECT_TRUE(r && r->status == 201);
    return r ? json::parse(r->body).value("id", "") : "";
  }
  std::size_t meshes() { return store->list(store::Kind::Mesh, std::nullopt, 100, {}).size(); }

  ServerOptions options;
  proto::Intrinsics k;
};

std::string chunk(const std::string& data) {
  char size[32];
  std::snprintf(size, sizeof size, "%zx\r\n", data.size());
  return size + data + "\r\n";
}

TEST_F(HardeningTest, ChunkedBodiesOverTheLimitAre413AndNothingIsStored) {
  start();
  const std::string ply = mesh::write_mesh(test::box_mesh({0, 0, 0}, {0.5, 0.5, 0.5}),
                                           mesh::Format::Ply, {.ascii = true});
  const long rss0 = rss_kib();
  Raw c(port());
  ASSERT_TRUE(
      c.send("POST /v1/meshes?subdivide=1 HTTP/1.1\r\nHost: x\r\nContent-Type: model/ply"
             "\r\nTransfer-Encoding: chunked\r\n\r\n" +
             chunk(ply)));
  // Up to 64 MiB of chunks against a 1 MiB limit: refused once past the limit, before the end.
  const std::string piece(64u << 10, ' ');
  int sent = 0;
  while (sent < 1024 && !c.readable() && c.send(chunk(piece))) ++sent;
  std::string body;
  EXPECT_EQ(c.answer(5, &body), 413) << body;
  EXPECT_EQ(code_of(body), "payload_too_large") << body;
  EXPECT_LT(sent, 1024) << "the answer came only after the whole body";
  EXPECT_LT(rss_kib() - rss0, 16 * 1024) << "KiB more after a refused 64 MiB chunked body";
  EXPECT_EQ(meshes(), 0u);
  // Under the limit the same chunked upload is a mesh job.
  Raw ok(port());
  ASSERT_TRUE(
      ok.send("POST /v1/meshes?subdivide=1 HTTP/1.1\r\nHost: x\r\nContent-Type: "
              "model/ply\r\nTransfer-Encoding: chunked\r\n\r\n" +
              chunk(ply) + "0\r\n\r\n"));
  EXPECT_EQ(ok.answer(10, &body), 201) << body;
  EXPECT_EQ(meshes(), 1u);
}

TEST_F(HardeningTest, BodiesBeyondTheMemoryBudgetGet503BeforeTheyAreRead) {
  options.max_body_memory_bytes = 3u << 19;  // 1.5 MiB: one 1 MiB body at a time
  start();
  Raw first(port());
  ASSERT_TRUE(
      first.send("POST /v1/meshes?subdivide=1 HTTP/1.1\r\nHost: x\r\nContent-Type: "
                 "model/ply\r\nContent-Length: 1048576\r\n\r\nply\n"));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // it holds its 1 MiB now
  Raw second(port());
  ASSERT_TRUE(
      second.send("POST /v1/meshes?subdivide=1 HTTP/1.1\r\nHost: x\r\nContent-Type: "
                  "model/ply\r\nContent-Length: 1048576\r\n\r\n"));
  std::string body;
  EXPECT_EQ(second.answer(5, &body), 503) << body;
  EXPECT_EQ(code_of(body), "busy");
  // The first ends (a broken mesh: 400), and its share is given back.
  first.send(std::string(1048576 - 4, ' '));
  EXPECT_EQ(first.answer(5, &body), 400) << body;
  const std::string ply = mesh::write_mesh(test::box_mesh({0, 0, 0}, {0.5, 0.5, 0.5}),
                                           mesh::Format::Ply, {.ascii = true});
  EXPECT_EQ(client->Post("/v1/meshes?subdivide=1", ply, "model/ply")->status, 201);
}

TEST_F(HardeningTest, TheTokenIsCheckedBeforeTheBodyIsRead) {
  options.tokens =
      std::make_shared<const Tokens>(Tokens::parse("write write-token-0123456789\n", "tokens"));
  start();
  // A 200 MB chunked body without a token: 401 after the headers, within a second.
  Raw c(port());
  const auto t0 = Clock::now();
  ASSERT_TRUE(
      c.send("POST /v1/meshes HTTP/1.1\r\nHost: x\r\nContent-Type: model/ply\r\n"
             "Transfer-Encoding: chunked\r\n\r\n"));
  const std::string piece(64u << 10, 'x');
  std::size_t sent = 0;
  while (sent < 3200 && !c.readable() && c.send(chunk(piece))) ++sent;
  std::string body;
  EXPECT_EQ(c.answer(5, &body), 401) << body;
  EXPECT_LT(since(t0), 1.0);
  EXPECT_LT(sent, 3200u) << "the 401 came only after the whole body";
  // The same with Content-Length 200 MB and Expect: 100-continue: the 401 comes instead of 100.
  Raw e(port());
  ASSERT_TRUE(
      e.send("POST /v1/meshes HTTP/1.1\r\nHost: x\r\nContent-Type: model/ply\r\n"
             "Content-Length: 200000000\r\nExpect: 100-continue\r\n\r\n"));
  EXPECT_EQ(e.answer(2, &body), 401) << body;
  EXPECT_EQ(meshes(), 0u);
}

TEST_F(HardeningTest, HeadersOverTheCapsAre431AndCounted) {
  options.connection.max_header_bytes = 16u << 10;
  options.connection.max_header_lines = 50;
  start();
  std::string many = "GET /healthz HTTP/1.1\r\nHost: x\r\n";
  for (int i = 0; i < 60; ++i) many += "X-Filler-" + std::to_string(i) + ": 1\r\n";
  Raw a(port());
  ASSERT_TRUE(a.send(many + "\r\n"));
  std::string body;
  EXPECT_EQ(a.answer(5, &body), 431) << body;
  EXPECT_EQ(code_of(body), "headers_too_large");
  // One header line of 1 MiB: cut at 16 KiB (the line is never buffered whole).
  Raw b(port());
  b.send("GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: ");
  const std::string piece(64u << 10, 'a');
  for (int sent = 0; sent < 16 && !b.readable() && b.send(piece);) ++sent;
  EXPECT_EQ(b.answer(5, &body), 431) << body;
  // A request line without an end, past the cap: 431 too (cpp-httplib would buffer it all).
  Raw u(port());
  u.send("GET /" + std::string(20000, 'a'));
  EXPECT_EQ(u.answer(5, &body), 431) << body;
  EXPECT_EQ(answered(*client, 431), 3);
  // Within the caps (49 headers) all is well.
  std::string fine = "GET /healthz HTTP/1.1\r\nHost: x\r\n";
  for (int i = 0; i < 48; ++i) fine += "X-Filler-" + std::to_string(i) + ": 1\r\n";
  Raw f(port());
  ASSERT_TRUE(f.send(fine + "Connection: close\r\n\r\n"));
  EXPECT_EQ(f.answer(5, &body), 200) << body;
}

TEST_F(HardeningTest, FormEncodedBodiesAre415NamingTheTypesThatWork) {
  start();
  const std::string ply = mesh::write_mesh(test::box_mesh({0, 0, 0}, {0.5, 0.5, 0.5}),
                                           mesh::Format::Ply, {.ascii = false});
  // What `curl --data-binary @mesh.ply` sends for a mesh over cpp-httplib's 8 KiB form limit
  // (which answered 413).
  const std::string big = ply + std::string(20000, '\0');
  auto r = client->Post("/v1/meshes?subdivide=1", big, "application/x-www-form-urlencoded");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 415) << r->body;
  EXPECT_EQ(code_of(r->body), "unsupported_media_type");
  EXPECT_NE(r->body.find("model/ply"), std::string::npos) << r->body;
  EXPECT_NE(r->body.find("application/octet-stream"), std::string::npos) << r->body;
  auto s = client->Post("/v1/scans", "{}", "application/x-www-form-urlencoded");
  ASSERT_TRUE(s);
  EXPECT_EQ(s->status, 415);
  EXPECT_NE(s->body.find("application/json"), std::string::npos) << s->body;
  EXPECT_EQ(client->Post("/v1/meshes?subdivide=1", ply, "model/ply")->status, 201);
  // An API message names the JSON field or parameter, never a CLI flag.
  auto bad = client->Post("/v1/meshes?smooth=wavy", ply, "model/ply");
  ASSERT_EQ(bad->status, 400);
  EXPECT_EQ(bad->body.find("--"), std::string::npos) << bad->body;
  EXPECT_NE(bad->body.find("smooth: 'wavy' is not none, isotropic or anisotropic"),
            std::string::npos)
      << bad->body;
}

TEST_F(HardeningTest, InvalidUtf8IsA400WithValidJsonAndIsCounted) {
  start();
  const long before = answered(*client, 400);
  for (const char* target : {"/v1/scans/%FF%FE", "/v1/scans?state=%C3%28", "/v1/%FFx"}) {
    Raw c(port());
    ASSERT_TRUE(c.send(std::string("GET ") + target + " HTTP/1.1\r\nHost: x\r\n\r\n"));
    std::string body;
    const int status = c.answer(5, &body);
    EXPECT_GE(status, 400) << target;
    EXPECT_LT(status, 500) << target << " " << body;
    EXPECT_FALSE(code_of(body).empty()) << target << " " << body;
  }
  auto j = client->Post("/v1/scans", std::string("{\"name\": \"\xff\xfe\"}"), "application/json");
  ASSERT_TRUE(j);
  EXPECT_EQ(j->status, 400) << j->body;
  EXPECT_EQ(code_of(j->body), "invalid_json");
  const std::string ply = mesh::write_mesh(test::box_mesh({0, 0, 0}, {0.5, 0.5, 0.5}),
                                           mesh::Format::Ply, {.ascii = true});
  auto n = client->Post("/v1/meshes?subdivide=1&name=%FF", ply, "model/ply");
  EXPECT_EQ(n->status, 400) << n->body;
  EXPECT_EQ(code_of(n->body), "invalid_parameter") << n->body;
  // Two GETs (id, parameter) and two POSTs are 400s, the unknown route a 404: all counted.
  EXPECT_EQ(answered(*client, 400) - before, 4);
  EXPECT_EQ(answered(*client, 404), 1);
  EXPECT_EQ(answered(*client, 500), 0);
}

TEST_F(HardeningTest, SlowHeadersAndSlowBodiesAre408AndConnectionsOverTheCap503) {
  options.connection.header_timeout_s = 1;
  options.connection.min_body_bytes_per_s = 1000;
  options.connection.rate_window_s = 1;
  options.connection.max_connections = 6;
  start();
  std::string body;
  {
    Raw slow(port());
    const auto t0 = Clock::now();
    for (char ch : std::string("GET /healthz HTTP/1.1\r\n")) {
      if (!slow.send(std::string(1, ch)) || slow.readable(300)) break;
    }
    EXPECT_EQ(slow.answer(3, &body), 408) << body;
    expect_about_1s(since(t0));
  }
  {
    // A body at 10 bytes/s where 1000 are needed: cut after the first 1 s window.
    Raw trickle(port());
    trickle.send(
        "POST /v1/meshes?subdivide=1 HTTP/1.1\r\nHost: x\r\nContent-Type: "
        "model/ply\r\nContent-Length: 100000\r\n\r\n");
    const auto t1 = Clock::now();
    while (since(t1) < 4 && !trickle.readable(100)) trickle.send("x");
    EXPECT_EQ(trickle.answer(3, &body), 408) << body;
    EXPECT_EQ(code_of(body), "request_timeout");
    expect_about_1s(since(t1));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  // Six connections open (idle, not yet timed out): the seventh is told 503.
  std::vector<std::unique_ptr<Raw>> held;
  for (int i = 0; i < 6; ++i) held.push_back(std::make_unique<Raw>(port()));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  Raw over(port());
  EXPECT_EQ(over.answer(3, &body), 503) << body;
  EXPECT_EQ(code_of(body), "too_many_connections");
  held.clear();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_EQ(answered(*client, 408), 2);
  EXPECT_EQ(answered(*client, 503), 1);
}

TEST(AddressKey, IPv4AsItIsMappedIPv4AsIPv4AndIPv6ByItsSlash64) {
  auto v4 = [](const char* text) {
    sockaddr_storage a{};
    auto* in = reinterpret_cast<sockaddr_in*>(&a);
    in->sin_family = AF_INET;
    ::inet_pton(AF_INET, text, &in->sin_addr);
    return address_key(a);
  };
  auto v6 = [](const char* text) {
    sockaddr_storage a{};
    auto* in6 = reinterpret_cast<sockaddr_in6*>(&a);
    in6->sin6_family = AF_INET6;
    ::inet_pton(AF_INET6, text, &in6->sin6_addr);
    return address_key(a);
  };
  EXPECT_EQ(v4("127.0.0.2"), "127.0.0.2");
  EXPECT_EQ(v6("::ffff:10.1.2.3"), "10.1.2.3");
  // Every address of one /64 (what one host or home network is given) counts as one client.
  EXPECT_EQ(v6("2001:db8:1:2:aaaa:bbbb:cccc:dddd"), "2001:db8:1:2::/64");
  EXPECT_EQ(v6("2001:db8:1:2::1"), "2001:db8:1:2::/64");
  EXPECT_NE(v6("2001:db8:1:3::1"), v6("2001:db8:1:2::1"));
  EXPECT_EQ(v6("::1"), "::/64");
  sockaddr_storage unix_peer{};
  unix_peer.ss_family = AF_UNIX;
  EXPECT_EQ(address_key(unix_peer), "");
}

TEST_F(HardeningTest, OneAddressOverItsConnectionCapIs429PromptlyAndOthersAreServed) {
  options.connection.max_connections_per_address = 4;
  start();
  auto healthz = [](Raw& r) {
    return r.send("GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n") ? r.answer(3) : 0;
  };
  // Four idle connections from 127.0.0.2 fill its share: the fifth is refused at once.
  std::vector<std::unique_ptr<Raw>> held;
  for (int i = 0; i < 4; ++i) {
    held.push_back(std::make_unique<Raw>(port(), "127.0.0.2"));
    ASSERT_TRUE(held.back()->connected());
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  std::string body;
  {
    Raw over(port(), "127.0.0.2");
    ASSERT_TRUE(over.connected());
    const auto t0 = Clock::now();
    over.send("GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n");
    EXPECT_EQ(over.answer(3, &body), 429) << body;
    EXPECT_LT(since(t0), 0.5);
    EXPECT_EQ(code_of(body), "too_many_connections_from_address");
    EXPECT_NE(body.find("127.0.0.2"), std::string::npos) << body;
  }
  // Another address is served meanwhile, and so is each of the four held connections.
  Raw other(port(), "127.0.0.3");
  EXPECT_EQ(healthz(other), 200);
  EXPECT_EQ(healthz(*held[0]), 200);
  // One of the four closes: a new connection from 127.0.0.2 is served again.
  held.pop_back();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  Raw again(port(), "127.0.0.2");
  EXPECT_EQ(healthz(again), 200);
  // Counted, both as an answer and as a refused connection.
  EXPECT_EQ(answered(*client, 429), 1);
  auto m = client->Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("fusiond_connections_refused_total{reason=\"per_address\"} 1\n"),
            std::string::npos)
      << m->body;
  EXPECT_NE(m->body.find("fusiond_connections_refused_total{reason=\"total\"} 0\n"),
            std::string::npos);
}

TEST_F(HardeningTest, TheConnectionCapPerAddressIsOffAtZero) {
  options.connection.max_connections_per_address = 0;
  start();
  std::vector<std::unique_ptr<Raw>> held;
  for (int i = 0; i < 80; ++i) held.push_back(std::make_unique<Raw>(port(), "127.0.0.2"));
  Raw last(port(), "127.0.0.2");
  ASSERT_TRUE(last.send("GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n"));
  EXPECT_EQ(last.answer(3), 200);
  EXPECT_EQ(answered(*client, 429), 0);
}

TEST_F(HardeningTest, ThreeHundredSlowlorisSocketsLeaveHealthzAndUploadsServed) {
  constexpr int kSlow = 300;
  options.connection.header_timeout_s = 30;  // they stay for the whole test
  options.max_body_bytes = 8u << 20;
  start();
  const auto frame = test::synthetic_scan(1, k)[0];
  const std::string id = create_scan();
  const long rss0 = rss_kib();
  // From six addresses, 50 each: under the per-address cap (64), as a distributed attack is.
  const char* from[] = {"127.0.0.2", "127.0.0.3", "127.0.0.4",
                        "127.0.0.5", "127.0.0.6", "127.0.0.7"};
  std::vector<std::unique_ptr<Raw>> slow;
  for (int i = 0; i < kSlow; ++i) {
    slow.push_back(std::make_unique<Raw>(port(), from[i % 6]));
    ASSERT_TRUE(slow.back()->connected());
    slow.back()->send("G");
  }
  const std::string trickle = "ET /healthz HTTP/1.1\r\nHost: x\r\nX-a: b\r\n";
  std::vector<double> ms;  // /healthz latencies
  int uploads = 0, health = 0, steps = 0;
  const auto t0 = Clock::now();
  for (std::size_t step = 0; since(t0) < 10 && step < trickle.size(); ++step, ++steps) {
    for (auto& s : slow) s->send(std::string(1, trickle[step]));  // one byte each per step
    for (int probe = 0; probe < 5; ++probe) {
      httplib::Client c("127.0.0.1", port());
      const auto p0 = Clock::now();
      auto h = c.Get("/healthz");
      ms.push_back(since(p0) * 1000);
      health += h && h->status == 200;
      std::this_thread::sleep_for(std::chrono::milliseconds(40));
    }
    httplib::Client u("127.0.0.1", port());
    httplib::MultipartFormDataItems items = {{"depth", frame.depth_png, "depth.png", "image/png"},
                                             {"color", frame.color_png, "color.png", "image/png"}};
    auto r = u.Post(("/v1/scans/" + id + "/frames").c_str(), items);
    uploads += r && r->status == 202;
  }
  const long rss1 = rss_kib();
  EXPECT_GE(server->open_connections(), kSlow);
  EXPECT_LE(server->open_connections(), kSlow + 2);
  EXPECT_GE(steps, 10);
  EXPECT_EQ(health, 5 * steps);
  EXPECT_EQ(uploads, steps);
  EXPECT_EQ(store->get(store::Kind::Scan, id).frames, steps);
  // Within 100 ms, but for one probe in a hundred on a machine shared with builds.
  std::sort(ms.begin(), ms.end());
  const double p99 = ms[ms.size() * 99 / 100], worst = ms.back();
  EXPECT_LT(p99, 100.0);
  EXPECT_LT(worst, 1000.0);
  // Per slow connection: a thread (stack pages touched) and a 16 KiB read buffer.
  EXPECT_LT(rss1 - rss0, 200 * 1024) << "KiB for " << kSlow << " connections";
  std::printf(
      "slowloris: %d sockets held %.1f s, %d /healthz (median %.1f ms, p99 %.1f ms, worst "
      "%.1f ms), %d uploads, RSS +%ld KiB\n",
      kSlow, since(t0), health, ms[ms.size() / 2], p99, worst, uploads, rss1 - rss0);
  slow.clear();
}

TEST_F(HardeningTest, ATricklingStreamIsCutAndFreesItsSlotAndClaim) {
  options.max_streams = 1;
  options.stream.idle_s = 1;
  options.stream.min_bytes_per_s = 1024;
  start();
  const std::string id = create_scan();
  Raw c(port());
  ASSERT_TRUE(c.send("POST /v1/scans/" + id +
                     "/stream HTTP/1.1\r\nHost: x\r\nContent-Type: "
                     "application/vnd.fusiond.frame-stream\r\nTransfer-Encoding: chunked\r\n\r\n" +
                     chunk(stream_writer::preamble())));
  const auto t0 = Clock::now();
  while (since(t0) < 5 && !c.readable(300)) c.send(chunk("\x01"));
  std::string body;
  EXPECT_EQ(c.answer(3, &body), 408) << body;
  EXPECT_EQ(code_of(body), "stream_too_slow");
  expect_about_1s(since(t0));
  // The slot and the scan's claim are free: another stream on the same scan goes through.
  auto r = client->Get(("/v1/scans/" + id).c_str());
  EXPECT_EQ(json::parse(r->body)["streaming"], false);
  auto s = client->Post(("/v1/scans/" + id + "/stream").c_str(),
                        stream_writer::preamble() + stream_writer::end(),
                        "application/vnd.fusiond.frame-stream");
  ASSERT_TRUE(s);
  EXPECT_EQ(s->status, 200) << s->body;
  EXPECT_EQ(json::parse(s->body)["frames"], 0);
}

}  // namespace
}  // namespace fusion::http
