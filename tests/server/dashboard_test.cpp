// The dashboard: the static handler (content types, index at /, three.js under /vendor/, no way
// out of the web root), the jobs' 256-bin histograms in the stats, and the page itself in real
// headless Chromium against a fusiond on loopback with a token file and a finished synthetic
// scan: without a token the page says it needs one and lists nothing; given the read token in the
// link's fragment it lists the scan, loads its preview images, charts its before/after
// histograms and loads its GLB with three.js. Skips (saying so) when chromium is not installed.

#include <gtest/gtest.h>
#include <httplib.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <regex>
#include <set>
#include <thread>

#include "server/http/server.hpp"
#include "server/http/static_files.hpp"
#include "tests/server/loopback.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"
#include "tests/support/gpu_test.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

const fs::path kWeb = FUSION_WEB_DIR;

Request get(const std::string& path) {
  Request r;
  r.method = "GET";
  r.path = path;
  return r;
}

class StaticFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = test::fresh_temp_path("static");
    store = std::make_unique<store::Store>(dir / "data");
    api = std::make_unique<Api>(*store, nullptr, metrics, nullptr, "no device in this test");
    api->set_web_root(kWeb);
  }
  void TearDown() override {
    api.reset();
    store.reset();
    fs::remove_all(dir);
  }
  fs::path dir;
  daemon::Metrics metrics;
  std::unique_ptr<store::Store> store;
  std::unique_ptr<Api> api;
};

TEST_F(StaticFiles, ServesTheDashboardWithItsContentTypes) {
  Response index = api->handle(get("/"));
  ASSERT_EQ(index.status, 200) << index.body;
  EXPECT_EQ(index.content_type, "text/html; charset=utf-8");
  EXPECT_NE(index.body.find("<title>fusiond</title>"), std::string::npos);
  EXPECT_EQ(api->handle(get("/index.html")).body, index.body);
  Response js = api->handle(get("/app.js"));
  ASSERT_EQ(js.status, 200);
  EXPECT_EQ(js.content_type, "text/javascript; charset=utf-8");
  EXPECT_EQ(api->handle(get("/style.css")).content_type, "text/css; charset=utf-8");
  // The API is unchanged beside it.
  EXPECT_EQ(api->handle(get("/healthz")).status, 200);
  EXPECT_EQ(api->handle(get("/v1/scans")).content_type, "application/json");
  EXPECT_EQ(static_content_type("a.PNG"), "image/png");
  EXPECT_EQ(static_content_type("noext"), "application/octet-stream");
}

TEST_F(StaticFiles, ServesThreeJsUnderVendor) {
  if (!fs::exists(kWeb / "node_modules/three/build/three.module.js"))
    GTEST_SKIP() << "server/web/node_modules is missing: run setup.sh (npm ci)";
  Response three = api->handle(get("/vendor/three/build/three.module.js"));
  ASSERT_EQ(three.status, 200);
  EXPECT_EQ(three.content_type, "text/javascript; charset=utf-8");
  EXPECT_GT(three.body.size(), 100000u);
  EXPECT_EQ(api->handle(get("/vendor/three/examples/jsm/loaders/GLTFLoader.js")).status, 200);
}

TEST_F(StaticFiles, NothingOutsideTheWebRootOrSetupFilesIsServed) {
  fs::create_directories(dir / "data");
  for (const std::string path :
       {"/../README.md", "/vendor/../../README.md", "/vendor/../package.json", "/package.json",
        "/package-lock.json", "/node_modules/three/package.json", "/.gitignore", "/%2e%2e/x",
        "/vendor/", "/vendor", "/vendor/playwright-core/package.json", "/a\\..\\b", "/nosuch.html",
        "/v1/nosuch", "/app.js/"}) {
    Response r = api->handle(get(path));
    EXPECT_EQ(r.status, 404) << path << ": " << r.body.substr(0, 200);
    EXPECT_EQ(r.content_type, "application/json") << path;
  }
  // A symlink inside the root that leads out of it is refused too.
  const fs::path link = kWeb / "escape-test-link.txt";
  std::error_code ec;
  fs::create_symlink(fs::absolute("/etc/hostname"), link, ec);
  if (!ec) {
    EXPECT_EQ(api->handle(get("/escape-test-link.txt")).status, 404);
    fs::remove(link);
  }
  // POST / is not a static route: the route table answers 405 and says what is allowed.
  Request post = get("/");
  post.method = "POST";
  const Response refused = api->handle(post);
  EXPECT_EQ(refused.status, 405);
  bool allow_get = false;
  for (const auto& [name, value] : refused.headers)
    allow_get = allow_get || (name == "Allow" && value.find("GET") != std::string::npos);
  EXPECT_TRUE(allow_get) << "405 without an Allow header naming GET";
}

// Runs a command, returns its stdout.
std::string capture(const std::string& command) {
  std::string out;
  FILE* p = ::popen(command.c_str(), "r");
  if (!p) return out;
  std::array<char, 65536> buf;
  std::size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  ::pclose(p);
  return out;
}

std::string chromium_binary() {
  for (const char* c : {"/usr/bin/chromium", "/usr/bin/chromium-browser"})
    if (::access(c, X_OK) == 0) return c;
  return "";
}

// An attribute's value on the first element whose opening tag contains `marker`.
std::string attribute(const std::string& dom, const std::string& marker, const std::string& name) {
  auto at = dom.find(marker);
  if (at == std::string::npos) return "";
  auto open = dom.rfind('<', at);
  auto close = dom.find('>', at);
  const std::string tag = dom.substr(open, close - open);
  std::smatch m;
  if (std::regex_search(tag, m, std::regex(" " + name + "=\"([^\"]*)\""))) return m[1];
  return "";
}

class DashboardChromium : public test::GpuTest {};

TEST_F(DashboardChromium, NeedsATokenThenListsAFinishedScanWithPreviewHistogramAnd3DView) {
  const std::string chromium = chromium_binary();
  if (chromium.empty()) GTEST_SKIP() << "chromium is not installed (setup.sh installs it)";
  if (!fs::exists(kWeb / "node_modules/three"))
    GTEST_SKIP() << "server/web/node_modules is missing: run setup.sh (npm ci)";
  // The daemon's data and the browser profiles, in one folder.
  const fs::path dir = test::fresh_temp_path("dashboard");
  test::LoopbackService fusiond;
  fusiond.open(dir / "data", ctx);
  fusiond.api->set_web_root(kWeb);
  // fusiond with a token file: the page needs the read token, which a link hands it in its
  // fragment (#token=...); previews and the GLB then go out with it as access_token.
  const std::string write_token = "write-token-0123456789", read_token = "read-token-0123456789";
  ServerOptions o;
  o.tokens = std::make_shared<Tokens>(
      Tokens::parse("write " + write_token + "\nread " + read_token + "\n", "tokens"));
  fusiond.start(o);
  httplib::Client& client = *fusiond.client;
  client.set_bearer_token_auth(write_token.c_str());

  // A finished scan: 6 synthetic frames, enhanced by global equalization (colour histograms).
  const auto k = test::small_intrinsics();
  auto created = client.Post("/v1/scans",
                             test::scan_request(k, {{"enhance", {{"equalize", "global"}}}}).dump(),
                             "application/json");
  ASSERT_TRUE(created);
  ASSERT_EQ(created->status, 201) << created->body;
  const std::string id = json::parse(created->body)["id"];
  for (const auto& f : test::synthetic_scan(6, k)) {
    httplib::MultipartFormDataItems items = {{"depth", f.depth_png, "d.png", "image/png"},
                                             {"color", f.color_png, "c.png", "image/png"},
                                             {"timestamp", std::to_string(f.timestamp), "", ""}};
    auto r = client.Post(("/v1/scans/" + id + "/frames").c_str(), items);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 202) << r->body;
  }
  ASSERT_EQ(client.Post(("/v1/scans/" + id + "/finish").c_str())->status, 202);
  json rec;
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(90);) {
    rec = json::parse(client.Get(("/v1/scans/" + id).c_str())->body);
    if (rec["state"] == "done" || rec["state"] == "failed") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_EQ(rec["state"], "done") << rec.dump();
  // The job's stats carry both 256-bin histograms, each counting every vertex once.
  const json& h = rec["stats"]["enhance"]["histograms"];
  ASSERT_EQ(h["before"].size(), 256u);
  ASSERT_EQ(h["after"].size(), 256u);
  std::uint64_t before = 0, after = 0;
  for (const auto& v : h["before"]) before += v.get<std::uint64_t>();
  for (const auto& v : h["after"]) after += v.get<std::uint64_t>();
  const auto vertices = rec["stats"]["enhance"]["before"]["vertices"].get<std::uint64_t>();
  EXPECT_EQ(before, vertices);
  EXPECT_EQ(after, vertices);
  EXPECT_GT(vertices, 100u);

  // The page in headless Chromium, no network beyond loopback; virtual time lets the polls and
  // the module imports finish before the DOM is dumped.
  const std::string url = "http://127.0.0.1:" + std::to_string(fusiond.server->port()) + "/";
  auto dump_dom = [&](const std::string& page, const std::string& profile, int budget_ms) {
    const auto t0 = Clock::now();
    const std::string dom =
        capture("timeout 90 " + chromium +
                " --headless --no-sandbox --disable-gpu --no-first-run --disable-extensions"
                " --disable-background-networking --disable-sync --metrics-recording-only"
                " --user-data-dir=" +
                (dir / profile).string() + " --virtual-time-budget=" + std::to_string(budget_ms) +
                " --dump-dom '" + page + "' 2>/dev/null");
    std::cout << "chromium --dump-dom " << page << " took "
              << std::chrono::duration<double>(Clock::now() - t0).count() << " s, " << dom.size()
              << " bytes\n";
    return dom;
  };
  // Without the token: the page says it needs one and lists nothing.
  const std::string locked = dump_dom(url, "profile-locked", 3000);
  EXPECT_EQ(attribute(locked, "id=\"health\"", "data-auth"), "needed") << locked.substr(0, 2000);
  EXPECT_NE(locked.find("fusiond needs a token"), std::string::npos);
  EXPECT_EQ(locked.find("data-id=\"" + id + "\""), std::string::npos);
  const std::string dom = dump_dom(url + "#token=" + read_token, "profile", 15000);
  fusiond.stop();
  fs::remove_all(dir);

  ASSERT_NE(dom.find("<table id=\"scans\""), std::string::npos) << dom.substr(0, 2000);
  // The scan's row, in state done, with its name.
  EXPECT_EQ(attribute(dom, "data-id=\"" + id + "\"", "data-state"), "done") << dom;
  EXPECT_NE(dom.find("<td>room</td>"), std::string::npos);
  // Both previews loaded: the image's naturalWidth is the scan's width.
  EXPECT_EQ(attribute(dom, "alt=\"normals preview\"", "data-loaded"), std::to_string(k.width));
  EXPECT_EQ(attribute(dom, "alt=\"colour preview\"", "data-loaded"), std::to_string(k.width));
  // The histogram chart: 256 bins, totals as in the stats, bars drawn for both.
  EXPECT_EQ(attribute(dom, "class=\"histogram\"", "data-bins"), "256");
  EXPECT_EQ(attribute(dom, "class=\"histogram\"", "data-total-before"), std::to_string(before));
  EXPECT_EQ(attribute(dom, "class=\"histogram\"", "data-total-after"), std::to_string(after));
  const auto before_at = dom.find("<g class=\"before\">"),
             after_at = dom.find("<g class=\"after\">");
  ASSERT_NE(before_at, std::string::npos);
  ASSERT_NE(after_at, std::string::npos);
  auto bars = [&](std::size_t from, std::size_t to) {
    int n = 0;
    for (auto p = dom.find("<rect", from); p != std::string::npos && p < to;
         p = dom.find("<rect", p + 1))
      ++n;
    return n;
  };
  EXPECT_GE(bars(before_at, after_at), 5);
  EXPECT_GE(bars(after_at, dom.find("</g>", after_at)), 5);
  // Download links for the mesh formats, and three.js loaded the GLB.
  EXPECT_NE(dom.find("/v1/scans/" + id + "/mesh?format=glb&amp;variant=enhanced"),
            std::string::npos);
  EXPECT_NE(dom.find("/v1/scans/" + id + "/mesh?format=stl&amp;variant=raw"), std::string::npos);
  EXPECT_EQ(attribute(dom, "id=\"viewer\"", "data-state"), "loaded")
      << dom.substr(dom.find("id=\"viewer\""), 400);
  EXPECT_EQ(attribute(dom, "id=\"viewer\"", "data-vertices"), std::to_string(vertices));
  std::cout << "3D view: WebGL " << attribute(dom, "id=\"viewer\"", "data-webgl") << "\n";
}

TEST_F(DashboardChromium, AnOpenScansLivePreviewChangesWhileFramesStream) {
  if (chromium_binary().empty()) GTEST_SKIP() << "chromium is not installed (setup.sh installs it)";
  if (!fs::exists(kWeb / "node_modules/playwright-core"))
    GTEST_SKIP() << "server/web/node_modules is missing: run setup.sh (npm ci)";
  const fs::path dir = test::fresh_temp_path("dashboard-live");
  test::LoopbackService fusiond;
  daemon::LiveFusionOptions live;
  live.poll_s = 0.05;
  live.preview_min_interval_s = 0.1;
  fusiond.open(dir / "data", ctx, live);
  fusiond.api->set_web_root(kWeb);
  fusiond.start();
  httplib::Client& client = *fusiond.client;
  const auto k = test::small_intrinsics();
  auto created = client.Post("/v1/scans", test::scan_request(k).dump(), "application/json");
  ASSERT_EQ(created->status, 201) << created->body;
  const std::string id = json::parse(created->body)["id"];
  const auto frames = test::synthetic_scan(16, k);
  auto post = [&](httplib::Client& c, const test::UploadFrame& f) {
    httplib::MultipartFormDataItems items = {{"depth", f.depth_png, "d.png", "image/png"},
                                             {"color", f.color_png, "c.png", "image/png"},
                                             {"timestamp", std::to_string(f.timestamp), "", ""}};
    auto r = c.Post(("/v1/scans/" + id + "/frames").c_str(), items);
    return r && r->status == 202;
  };
  ASSERT_TRUE(post(client, frames[0]));
  // Frames keep arriving, one every 0.4 s, for as long as the page is watched (the camera goes
  // along its path and back again), however long Chromium takes to start.
  std::atomic<bool> streaming{true};
  std::thread uploader([&] {
    httplib::Client c("127.0.0.1", fusiond.server->port());
    for (std::size_t n = 1; streaming; ++n) {
      std::this_thread::sleep_for(std::chrono::milliseconds(400));
      const std::size_t m = frames.size() - 1, i = n % (2 * m);
      EXPECT_TRUE(post(c, frames[i <= m ? i : 2 * m - i]));
    }
  });
  const std::string url =
      "http://127.0.0.1:" + std::to_string(fusiond.server->port()) + "/#scans/" + id;
  // The page in real time (playwright-core drives Chromium), sampled at each of its polls.
  const std::string out =
      capture("timeout 120 node " + std::string(FUSION_TEST_DIR) + "/server/dashboard_live.mjs " +
              kWeb.string() + " '" + url + "' 30 2>&1");
  streaming = false;
  uploader.join();
  const json rec = json::parse(client.Get(("/v1/scans/" + id).c_str())->body);
  fusiond.stop();
  fs::remove_all(dir);

  std::cout << "the live panel at each poll: " << out << "\n";
  const json seen = json::parse(out, nullptr, false);
  ASSERT_TRUE(seen.is_object()) << out;
  ASSERT_FALSE(seen.contains("error")) << out;
  ASSERT_GE(seen["polls"].size(), 2u) << out;
  // Between two polls the preview image was replaced by a newer one (another ETag), more
  // than once, while the figures and the camera path grew.
  std::set<std::string> etags;
  for (const auto& p : seen["polls"])
    if (!p["etag"].get<std::string>().empty()) etags.insert(p["etag"]);
  EXPECT_GE(etags.size(), 2u) << out;
  EXPECT_GE(seen["changes"].get<int>(), 2) << out;
  const json& last = seen["polls"].back();
  EXPECT_EQ(last["state"], "receiving") << out;
  EXPECT_EQ(last["loaded"], std::to_string(k.width / 2)) << out;
  EXPECT_GE(last["fused"].get<int>(), 2) << out;
  EXPECT_GT(last["fused"].get<int>(), seen["polls"][0]["fused"].get<int>()) << out;
  EXPECT_GE(last["points"].get<int>(), 2) << out;
  EXPECT_NE(last["figures"].get<std::string>().find(" fused · "), std::string::npos) << out;
  EXPECT_GT(rec["live"]["frames_fused"].get<int>(), 2) << rec.dump();
}

}  // namespace
}  // namespace fusion::http
