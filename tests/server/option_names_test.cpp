// The checks across reconstruction options are written once (pipeline::validate) and name the
// options for whoever reads the message: an API client gets the request's JSON fields
// (options.truncation_m), a CLI user the flags (--truncation), both spelled by
// pipeline/option_ranges.hpp.

#include <gtest/gtest.h>

#include <string>

#include "server/daemon/spec.hpp"
#include "server/pipeline/option_ranges.hpp"
#include "server/pipeline/reconstruct.hpp"
#include "tests/server/scan_support.hpp"

namespace fusion::daemon {
namespace {

using nlohmann::json;

struct Case {
  const char* what;
  json options;                    // what the request's "options" adds to scan_request's
  std::vector<const char*> flags;  // what the CLI's message must name instead
};

// Each case breaks one check across options; a request names the JSON fields, the CLI its flags.
const Case kCases[] = {
    {"truncation under two voxels", {{"voxel_size_m", 0.02}, {"truncation_m", 0.03}},
     {"--truncation", "--voxel-size"}},
    {"max depth not above min depth", {{"min_depth_m", 2.0}, {"max_depth_m", 1.5}},
     {"--max-depth", "--min-depth"}},
    {"a GPU budget too small for the host budget's table",
     {{"max_gpu_memory_mb", 16}, {"max_host_memory_mb", 4096}},
     {"--max-gpu-memory-mb", "--max-host-memory-mb"}},
    {"a volume under four voxels", {{"voxel_size_m", 0.1}, {"volume_size_m", 0.3}},
     {"--volume-size", "--voxel-size"}},
};

// The JSON field names of a case's options, as the API must spell them.
std::vector<std::string> fields(const Case& c) {
  std::vector<std::string> out;
  for (const auto& [key, value] : c.options.items()) out.push_back("options." + key);
  return out;
}

std::string api_message(const Case& c) {
  try {
    parse_scan_spec(test::scan_request(test::small_intrinsics(), c.options));
  } catch (const SpecError& e) {
    EXPECT_EQ(e.code(), "invalid_field") << c.what;
    return e.what();
  }
  ADD_FAILURE() << c.what << ": accepted";
  return "";
}

TEST(OptionNames, ApiMessagesNameTheRequestsJsonFieldsNeverFlags) {
  for (const Case& c : kCases) {
    const std::string m = api_message(c);
    for (const std::string& f : fields(c))
      EXPECT_NE(m.find(f), std::string::npos) << c.what << ": " << m;
    EXPECT_EQ(m.find("--"), std::string::npos) << c.what << ": " << m;
  }
}

TEST(OptionNames, CliMessagesNameTheFlagsNeverJsonFields) {
  for (const Case& c : kCases) {
    // The options of the case as the CLI's flags would set them.
    pipeline::ReconstructOptions o;
    o.voxel_size_m = c.options.value("voxel_size_m", 0.025f);
    if (c.options.contains("volume_size_m"))
      o.volume_size_m = c.options["volume_size_m"].get<float>();
    o.truncation_m = c.options.value("truncation_m", o.truncation_m);
    o.min_depth_m = c.options.value("min_depth_m", o.min_depth_m);
    o.max_depth_m = c.options.value("max_depth_m", o.max_depth_m);
    o.max_gpu_memory_mb = c.options.value("max_gpu_memory_mb", o.max_gpu_memory_mb);
    o.max_host_memory_mb = c.options.value("max_host_memory_mb", o.max_host_memory_mb);
    try {
      pipeline::validate(o);  // what `fusion reconstruct` runs
      ADD_FAILURE() << c.what << ": accepted";
    } catch (const std::invalid_argument& e) {
      const std::string m = e.what();
      for (const char* f : c.flags) EXPECT_NE(m.find(f), std::string::npos) << c.what << ": " << m;
      EXPECT_EQ(m.find("_m"), std::string::npos) << c.what << ": " << m;
      EXPECT_EQ(m.find("options."), std::string::npos) << c.what << ": " << m;
      EXPECT_EQ(m.rfind(c.flags[0], 0), 0u) << c.what << ": starts with the option at fault: " << m;
    }
    // The same options through the service's naming start with the field at fault.
    try {
      pipeline::validate(o, pipeline::Naming::Fields);
      ADD_FAILURE() << c.what << ": accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(std::string(e.what()).rfind("options.", 0), 0u) << e.what();
    }
  }
}

TEST(OptionNames, EveryReconstructionOptionHasBothNames) {
  for (const auto& r : pipeline::ranges::kAll) {
    const std::string flag = r.flag;
    if (flag.empty()) continue;  // the camera's fields: no flags
    EXPECT_EQ(pipeline::name_of(r, pipeline::Naming::Flags), flag);
    EXPECT_EQ(pipeline::name_of(r, pipeline::Naming::Fields), std::string("options.") + r.field);
  }
}

}  // namespace
}  // namespace fusion::daemon
