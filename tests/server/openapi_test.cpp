// proto/openapi.yaml against the API's own routing table (Api::routes(), the table handle()
// dispatches through): every route served is documented and every documented route served;
// each route's statuses are documented for it, and it documents none its handler cannot
// answer besides those any route may (x-common-responses, Api::common_statuses()); and every
// status written as a literal in the service's sources is one of those. The spec is read with
// Python's yaml (as cli.openapi_ranges does).

#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "server/http/api.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const fs::path kSource = FUSION_SOURCE_DIR;

json spec() {
  const std::string cmd =
      "python3 -c 'import json, sys, yaml; json.dump(yaml.safe_load(open(sys.argv[1])), "
      "sys.stdout)' '" + (kSource / "proto/openapi.yaml").string() + "'";
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return nullptr;
  std::string out;
  std::array<char, 65536> buf;
  for (std::size_t n; (n = std::fread(buf.data(), 1, buf.size(), p)) > 0;) out.append(buf.data(), n);
  ::pclose(p);
  return json::parse(out, nullptr, false);
}

std::string upper(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

class OpenApiTest : public ::testing::Test {
 protected:
  void SetUp() override {
    doc = spec();
    ASSERT_TRUE(doc.is_object() && doc.contains("paths")) << "proto/openapi.yaml did not parse";
    for (const auto& [path, item] : doc["paths"].items())
      for (const auto& [method, op] : item.items()) {
        if (method == "parameters") continue;
        std::set<int>& codes = documented[upper(method) + " " + path];
        const json responses = op.value("responses", json::object());
        for (const auto& [code, r] : responses.items()) codes.insert(std::stoi(code));
      }
    for (const RouteInfo& r : Api::routes()) served[r.method + " " + r.path] = r.statuses;
    for (int c : Api::common_statuses()) common.insert(c);
  }
  json doc;
  std::map<std::string, std::set<int>> documented;
  std::map<std::string, std::vector<int>> served;
  std::set<int> common;
};

TEST_F(OpenApiTest, EveryServedRouteIsDocumentedAndEveryDocumentedRouteServed) {
  ASSERT_GE(served.size(), 20u);
  for (const auto& [route, statuses] : served)
    EXPECT_TRUE(documented.count(route)) << route << " is served but not in proto/openapi.yaml";
  for (const auto& [route, codes] : documented)
    EXPECT_TRUE(served.count(route)) << route << " is in proto/openapi.yaml but not served";
}

TEST_F(OpenApiTest, EachRoutesStatusesAreDocumentedForItAndNoOthers) {
  for (const auto& [route, statuses] : served) {
    if (!documented.count(route)) continue;  // reported above
    const std::set<int>& doc_codes = documented[route];
    for (int s : statuses)
      EXPECT_TRUE(doc_codes.count(s)) << route << " answers " << s << ": not documented for it";
    for (int s : doc_codes)
      EXPECT_TRUE(common.count(s) ||
                  std::find(statuses.begin(), statuses.end(), s) != statuses.end())
          << route << " documents " << s << ", which its handler does not answer";
  }
  // What any route may answer is documented once, as a list.
  ASSERT_TRUE(doc.contains("x-common-responses"));
  std::set<int> listed;
  for (const auto& c : doc["x-common-responses"]) listed.insert(c.get<int>());
  EXPECT_EQ(listed, common);
}

TEST_F(OpenApiTest, EveryStatusTheSourcesWriteIsARoutesOrCommon) {
  std::set<int> known = common;
  for (const auto& [route, statuses] : served) known.insert(statuses.begin(), statuses.end());
  // ApiError(404, ...), error_response(409, ...), json_response(201, ...), answer_raw(strm, 429,
  // ...), {507, "insufficient_storage"}, out.status = 204.
  const std::regex literal(
      R"((?:ApiError|error_response|json_response|answer_raw)\((?:strm, )?([1-5][0-9][0-9])\b|)"
      R"(return \{([1-5][0-9][0-9]), "|status = ([1-5][0-9][0-9]);)");
  int found = 0;
  for (const char* dir : {"server/http", "server/daemon"})
    for (const auto& e : fs::directory_iterator(kSource / dir)) {
      if (e.path().extension() != ".cpp") continue;
      std::ifstream in(e.path());
      std::stringstream text;
      text << in.rdbuf();
      const std::string s = text.str();
      for (std::sregex_iterator m(s.begin(), s.end(), literal), end; m != end; ++m) {
        const std::string code = (*m)[1].matched ? (*m)[1] : (*m)[2].matched ? (*m)[2] : (*m)[3];
        ++found;
        EXPECT_TRUE(known.count(std::stoi(code)))
            << e.path().filename() << " writes status " << code
            << ", which neither a route nor x-common-responses documents";
      }
    }
  EXPECT_GE(found, 50);  // the pattern still finds the literals
}

}  // namespace
}  // namespace fusion::http
