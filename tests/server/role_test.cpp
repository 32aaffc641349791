// fusiond --role api opens no Vulkan device: it runs no jobs, so it must start and serve uploads
// on a machine without a driver or GPU, and load no Vulkan driver where there is one. Checked
// on the process itself: no Vulkan driver (ICD) library is mapped into it, while a worker node
// started the same way maps one (where this machine has a driver at all); with
// VK_ICD_FILENAMES pointing at nothing, an api node still starts, is ready and takes frames.

#include <gtest/gtest.h>
#include <httplib.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "tests/server/fusiond_node.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::test {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The Vulkan drivers (ICDs: libvulkan_lvp.so, libvulkan_radeon.so, libnvidia-glcore...) mapped
// into process `pid`; the loader itself (libvulkan.so.1) is linked in and does not count.
std::string vulkan_drivers(pid_t pid) {
  std::ifstream maps("/proc/" + std::to_string(pid) + "/maps");
  std::string out, line;
  while (std::getline(maps, line))
    if (line.find("libvulkan_") != std::string::npos ||
        line.find("libnvidia-glcore") != std::string::npos)
      out += line.substr(line.rfind(' ') + 1) + "\n";
  return out;
}

// The api node is ready, takes a scan and a frame (202), and reports device "none" in /metrics.
void serves_uploads(const Node& node) {
  httplib::Client c("127.0.0.1", node.port());
  c.set_read_timeout(30, 0);
  auto ready = c.Get("/readyz");
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200) << ready->body;
  const proto::Intrinsics k = small_intrinsics();
  const auto frames = synthetic_scan(1, k);
  auto r = c.Post("/v1/scans", scan_request(k).dump(), "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string id = json::parse(r->body)["id"];
  httplib::MultipartFormDataItems items = {
      {"depth", frames[0].depth_png, "depth.png", "image/png"},
      {"color", frames[0].color_png, "color.png", "image/png"},
      {"timestamp", std::to_string(frames[0].timestamp), "", ""}};
  auto fr = c.Post(("/v1/scans/" + id + "/frames").c_str(), items);
  ASSERT_TRUE(fr);
  EXPECT_EQ(fr->status, 202) << fr->body;
  auto metrics = c.Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_NE(metrics->body.find("fusiond_device_info{name=\"none\""), std::string::npos)
      << metrics->body;
}

TEST(Roles, AnApiNodeOpensNoVulkanDeviceAndServesUploads) {
  const fs::path root = fresh_temp_path("roles");
  Node api(root / "api", {"--role", "api"});
  ASSERT_NO_FATAL_FAILURE(api.start());
  EXPECT_EQ(vulkan_drivers(api.pid()), "");
  EXPECT_NE(api.read_log().find("no Vulkan device opened"), std::string::npos) << api.read_log();
  ASSERT_NO_FATAL_FAILURE(serves_uploads(api));
  // The check above can see a driver: a worker started alike opens the device.
  Node worker(root / "worker", {"--role", "worker"});
  ASSERT_NO_FATAL_FAILURE(worker.start());
  const std::string log = worker.read_log();
  if (log.find("fusiond: device ") != std::string::npos)
    EXPECT_NE(vulkan_drivers(worker.pid()), "") << log;
  else
    std::cout << "[   NOTE   ] no Vulkan driver on this machine: the worker opened no device\n";
  worker.kill(SIGKILL);  // a control only (and SIGTERM right after start can race serve())
  EXPECT_EQ(vulkan_drivers(api.pid()), "");  // still none after serving
  api.kill(SIGTERM);

  // No driver at all: the api node neither needs nor asks for one.
  const char* before = std::getenv("VK_ICD_FILENAMES");
  const std::string saved = before ? before : "";
  ::setenv("VK_ICD_FILENAMES", (root / "no-such-icd.json").c_str(), 1);
  Node bare(root / "bare", {"--role", "api"});
  bare.start();
  if (before)
    ::setenv("VK_ICD_FILENAMES", saved.c_str(), 1);
  else
    ::unsetenv("VK_ICD_FILENAMES");
  if (::testing::Test::HasFatalFailure()) return;
  EXPECT_EQ(bare.read_log().find("no Vulkan device,"), std::string::npos) << bare.read_log();
  ASSERT_NO_FATAL_FAILURE(serves_uploads(bare));
  bare.kill(SIGTERM);
  fs::remove_all(root);
}

}  // namespace
}  // namespace fusion::test
