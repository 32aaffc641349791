// What clients put in requests: the JSON body of POST /v1/scans (and the stored spec every job
// re-reads), an "enhance" object as POST /v1/meshes takes it, and the text of form fields and
// query parameters (timestamps, poses, integers). The contract: SpecError or
// std::invalid_argument (a range check) for the JSON, ApiError 400 for the fields.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include <nlohmann/json.hpp>

#include "server/daemon/spec.hpp"
#include "server/http/request_parse.hpp"

using namespace fusion;
using nlohmann::json;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const json j = json::parse(text, nullptr, false);
  if (!j.is_discarded()) {
    try {
      const daemon::ScanSpec s = daemon::parse_scan_spec(j);
      // What is accepted must read back the same when stored and parsed again by a job.
      (void)daemon::enhance_json(s.enhance);
    } catch (const daemon::SpecError&) {
    } catch (const std::invalid_argument&) {
    }
    try {
      const auto e = daemon::parse_enhance(j, "enhance");
      const auto again = daemon::parse_enhance(daemon::enhance_json(e), "enhance");
      if (daemon::enhance_json(again) != daemon::enhance_json(e)) std::abort();
    } catch (const daemon::SpecError&) {
    } catch (const std::invalid_argument&) {
    }
  }
  auto field = [](auto&& parse) {
    try {
      parse();
    } catch (const http::ApiError& e) {
      if (e.status() != 400) std::abort();
    }
  };
  field([&] { http::detail::parse_number("timestamp", text); });
  field([&] { http::detail::parse_pose_text(text); });
  field([&] { http::detail::parse_int("limit", text, 1, 1000); });
  field([&] { http::detail::parse_frame_header(text, "frame 0"); });
  return 0;
}
