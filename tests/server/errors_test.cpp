// The API's one error contract (server/http/errors.hpp): every exception type maps to the same
// status and code wherever it is answered, and messages echoing invalid UTF-8 serialise.

#include <gtest/gtest.h>

#include "mesh/io.hpp"
#include "server/daemon/live_scans.hpp"
#include "server/daemon/spec.hpp"
#include "server/http/api.hpp"
#include "server/http/errors.hpp"
#include "server/ingest/image.hpp"
#include "server/store/store.hpp"

namespace fusion::http {
namespace {

using nlohmann::json;

template <typename E, typename... Args>
ErrorKind kind_of(Args&&... args) {
  return classify(E(std::forward<Args>(args)...));
}

TEST(ErrorContract, EachExceptionHasOneStatusAndCode) {
  struct Case {
    ErrorKind got;
    int status;
    const char* code;
  };
  const Case cases[] = {
      {kind_of<ApiError>(409, "stream_active", "m"), 409, "stream_active"},
      {kind_of<daemon::SpecError>("unknown_field", "m"), 400, "unknown_field"},
      {kind_of<store::NotFound>("m"), 404, "not_found"},
      {kind_of<store::Conflict>("m"), 409, "conflict"},
      {kind_of<ingest::ImageSizeError>("m"), 400, "wrong_size"},
      {kind_of<ingest::ImageError>("m"), 400, "invalid_image"},
      {kind_of<mesh::FormatError>("m"), 400, "invalid_mesh"},
      {kind_of<daemon::NoDevice>("m"), 404, "no_device"},
      {kind_of<daemon::DeviceConflict>("m"), 409, "device_busy"},
      {kind_of<std::invalid_argument>("m"), 400, "bad_request"},
      {kind_of<std::runtime_error>("m"), 500, "internal"},
      {kind_of<std::bad_alloc>(), 500, "internal"},
  };
  for (const auto& c : cases) {
    EXPECT_EQ(c.got.status, c.status) << c.code;
    EXPECT_EQ(c.got.code, c.code);
  }
  bool thrown = false;
  try {
    const json j = json::parse("{");
  } catch (const json::exception& e) {
    thrown = true;
    EXPECT_EQ(classify(e).status, 400);
    EXPECT_EQ(classify(e).code, "invalid_json");
  }
  EXPECT_TRUE(thrown);
}

TEST(ErrorContract, ErrorBodiesEchoingInvalidUtf8AreValidJson) {
  const Response r =
      error_from(std::make_exception_ptr(store::NotFound("scan \xff\xfe\x80 not found")));
  EXPECT_EQ(r.status, 404);
  const json j = json::parse(r.body);  // throws if the body were not UTF-8 JSON
  EXPECT_EQ(j["error"]["code"], "not_found");
  EXPECT_EQ(j["error"]["message"], "scan \xEF\xBF\xBD\xEF\xBF\xBD\xEF\xBF\xBD not found");
  const Response unknown = error_from(std::make_exception_ptr(42));
  EXPECT_EQ(unknown.status, 500);
  EXPECT_TRUE(valid_utf8("h\xC3\xA9"));
  EXPECT_FALSE(valid_utf8("h\xC3("));
  EXPECT_EQ(clip(std::string(300, 'a'), 10), "aaaaaaaaaa...");
}

TEST(ErrorContract, InvalidUtf8InAPathIsA400ThatIsCounted) {
  const auto dir = std::filesystem::temp_directory_path() / "errors-test-store";
  std::filesystem::remove_all(dir);
  {
    store::Store store(dir);
    daemon::Metrics metrics;
    Api api(store, nullptr, metrics, nullptr, "no device");
    Request r;
    r.method = "GET";
    r.path = "/v1/scans/\xff\xfe";
    const Response bad_id = api.handle(r);
    EXPECT_EQ(bad_id.status, 400);
    EXPECT_EQ(json::parse(bad_id.body)["error"]["code"], "invalid_id");
    r.path = "/v1/\xc3(";
    EXPECT_EQ(api.handle(r).status, 404);
    const std::string m = metrics.prometheus();
    EXPECT_NE(m.find("fusiond_http_requests_total{method=\"GET\",code=\"400\"} 1"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("fusiond_http_requests_total{method=\"GET\",code=\"404\"} 1"),
              std::string::npos)
        << m;
  }
  std::filesystem::remove_all(dir);
}

TEST(ErrorContract, EnhanceMessagesNameJsonFieldsNotFlags) {
  try {
    daemon::parse_enhance({{"smooth", "wavy"}}, "options.enhance");
    FAIL() << "no error";
  } catch (const daemon::SpecError& e) {
    EXPECT_EQ(std::string(e.what()),
              "options.enhance.smooth: 'wavy' is not none, isotropic or anisotropic");
  }
  try {
    daemon::parse_enhance({{"equalize", "more"}}, "");
    FAIL() << "no error";
  } catch (const daemon::SpecError& e) {
    EXPECT_EQ(std::string(e.what()), "equalize: 'more' is not none, global or adaptive");
  }
}

}  // namespace
}  // namespace fusion::http
