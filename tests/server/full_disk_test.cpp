// A full disk and server paths (issue 19, item 7): ENOSPC and EDQUOT become store::StorageFull, which the API
// answers 507 insufficient_storage, storing nothing of the request; /readyz says not ready until
// the file system has room again; and no error message a client sees names a server path. The
// real full disk is a 8 MiB tmpfs, mounted where the test may (root in a container), skipped
// elsewhere; the mapping itself is checked everywhere.

#include <gtest/gtest.h>
#include <sys/mount.h>

#include <cerrno>
#include <filesystem>
#include <fstream>

#include "server/http/api.hpp"
#include "server/http/errors.hpp"
#include "server/store/files.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::http {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

TEST(FullDisk, NoSpaceAndQuotaAreStorageFullOtherErrnosAreNot) {
  for (int err : {ENOSPC, EDQUOT}) {
    try {
      store::throw_io_error("write", "/srv/fusiond/scans/a/frames/x.png", err);
      ADD_FAILURE() << "no exception";
    } catch (const store::StorageFull& e) {
      EXPECT_NE(std::string(e.what()).find("x.png: write: "), std::string::npos) << e.what();
    }
  }
  try {
    store::throw_io_error("create", "/srv/x", EACCES);
    ADD_FAILURE() << "no exception";
  } catch (const store::StorageFull&) {
    ADD_FAILURE() << "EACCES is not a full disk";
  } catch (const std::runtime_error&) {
  }
}

TEST(FullDisk, StorageFullIs507AndMessagesHideServerPaths) {
  const ErrorKind k = classify(store::StorageFull("m"));
  EXPECT_EQ(k.status, 507);
  EXPECT_EQ(k.code, "insufficient_storage");
  const Response r = error_from(std::make_exception_ptr(store::StorageFull(
      "/srv/fusiond/scans/0123/frames/ab.depth.png.1f.tmp: write: No space left on device")));
  EXPECT_EQ(r.status, 507);
  const std::string m = json::parse(r.body)["error"]["message"];
  EXPECT_EQ(m.find("/srv"), std::string::npos) << m;
  EXPECT_NE(m.find("disk is full"), std::string::npos) << m;
  EXPECT_NE(m.find("ab.depth.png.1f.tmp: write: No space left on device"), std::string::npos)
      << m;
  // Any 5xx: the store's errors name files by their absolute paths.
  const Response e = error_from(std::make_exception_ptr(
      std::runtime_error("/var/lib/fusiond/meshes/x/input.ply: cannot be read")));
  EXPECT_EQ(json::parse(e.body)["error"]["message"], "input.ply: cannot be read");
}

TEST(FullDisk, HidePathsKeepsWordsRoutesAndRelativeNames) {
  EXPECT_EQ(hide_paths("rename from /a/b/c.tmp to '/a/b/c': x"), "rename from c.tmp to 'c': x");
  EXPECT_EQ(hide_paths("/data/: Permission denied"), "(a server directory): Permission denied");
  EXPECT_EQ(hide_paths("frames/000001.png: bad, 1/2 done, /healthz"),
            "frames/000001.png: bad, 1/2 done, /healthz");
  EXPECT_EQ(hide_paths("(/x/y) [/p/q]"), "(y) [q]");
  EXPECT_EQ(hide_paths(""), "");
}

// A stored mesh that no longer reads back, and a job error naming a stored frame: the client sees
// neither the data directory nor a 400 that blames its request.
TEST(ServerPaths, StoredFilesAreNamedWithoutTheirDirectories) {
  const fs::path dir = test::fresh_temp_path("server-paths");
  {
    store::Store store(dir);
    daemon::Metrics metrics;
    Api api(store, nullptr, metrics, nullptr, "no device in this test");
    const store::Record job = store.create_mesh_job("m", json{{"enhance", json::object()}},
                                                    "ply\nformat ascii 1.0\nend_header\n", "ply");
    const auto claimed = store.claim_next();
    ASSERT_TRUE(claimed);
    store.put_output(store::Kind::Mesh, job.id, "mesh.ply", "not a ply");
    ASSERT_TRUE(store.complete(*claimed, json::object()));
    Request get;
    get.method = "GET";
    get.path = "/v1/meshes/" + job.id + "/mesh";
    get.query.emplace("format", "obj");
    const Response r = api.handle(get);
    EXPECT_EQ(r.status, 500) << r.body;
    const std::string m = json::parse(r.body)["error"]["message"];
    EXPECT_EQ(m.find(dir.string()), std::string::npos) << m;
    EXPECT_NE(m.find("mesh.ply"), std::string::npos) << m;

    const store::Record other = store.create_mesh_job("n", json{{"enhance", json::object()}},
                                                      "x", "ply");
    const auto claimed_other = store.claim_next();
    ASSERT_TRUE(claimed_other);
    ASSERT_TRUE(store.fail(*claimed_other,
                           (dir / "meshes" / other.id / "input.ply").string() + ": not a mesh"));
    get.path = "/v1/meshes/" + other.id;
    get.query.clear();
    const Response failed = api.handle(get);
    ASSERT_EQ(failed.status, 200) << failed.body;
    EXPECT_EQ(json::parse(failed.body)["error"], "input.ply: not a mesh") << failed.body;
  }
  fs::remove_all(dir);
}

// An 8 MiB tmpfs at a fresh path, unmounted (lazily) by the destructor; mounted() false where
// this process may not mount.
class Tmpfs {
 public:
  explicit Tmpfs(const fs::path& at) : at_(at) {
    fs::create_directories(at_);
    mounted_ = ::mount("tmpfs", at_.c_str(), "tmpfs", 0, "size=8m") == 0;
  }
  ~Tmpfs() {
    if (mounted_) ::umount2(at_.c_str(), MNT_DETACH);
    std::error_code ec;
    fs::remove_all(at_, ec);
  }
  bool mounted() const { return mounted_; }

 private:
  fs::path at_;
  bool mounted_ = false;
};

std::string filler_text(std::size_t n) {
  return std::string(n, 'f');
}

TEST(FullDisk, UploadsToAFullDiskAre507StoreNothingAndReadyzWaitsForRoom) {
  const fs::path root = test::fresh_temp_path("full-disk");
  Tmpfs tmpfs(root);
  if (!tmpfs.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (needs CAP_SYS_ADMIN)";
  const fs::path data = root / "data";
  {
    store::Store store(data);
    daemon::Metrics metrics;
    Api api(store, nullptr, metrics, nullptr, "no device in this test");
    const proto::Intrinsics k = test::small_intrinsics();
    Request create;
    create.method = "POST";
    create.path = "/v1/scans";
    create.headers["content-type"] = "application/json";
    create.body = test::scan_request(k).dump();
    Response made = api.handle(create);
    ASSERT_EQ(made.status, 201) << made.body;
    const std::string id = json::parse(made.body)["id"];
    const auto frames = test::synthetic_scan(1, k);
    auto upload = [&] {
      Request r;
      r.method = "POST";
      r.path = "/v1/scans/" + id + "/frames";
      r.multipart = true;
      r.headers["content-type"] = "multipart/form-data; boundary=x";
      r.parts = {{"depth", "d.png", "image/png", frames[0].depth_png}};
      return api.handle(r);
    };
    ASSERT_EQ(upload().status, 202);
    ASSERT_FALSE(store.check_writable());

    // Fill the file system until a frame no longer fits.
    const fs::path filler = root / "filler";
    {
      std::ofstream out(filler, std::ios::binary);
      const std::string block = filler_text(64 << 10);
      while (out.write(block.data(), block.size())) {
      }
    }
    const Response full = upload();
    EXPECT_EQ(full.status, 507) << full.body;
    const json j = json::parse(full.body);
    EXPECT_EQ(j["error"]["code"], "insufficient_storage");
    const std::string message = j["error"]["message"];
    EXPECT_EQ(message.find(root.string()), std::string::npos) << message;
    EXPECT_EQ(store.get(store::Kind::Scan, id).frames, 1);  // nothing of it kept
    const auto problem = store.check_writable();
    ASSERT_TRUE(problem);
    EXPECT_NE(problem->find("disk is full"), std::string::npos) << *problem;

    // Room again: ready, and uploads work.
    fs::remove(filler);
    EXPECT_FALSE(store.check_writable());
    EXPECT_EQ(upload().status, 202);
    EXPECT_EQ(store.get(store::Kind::Scan, id).frames, 2);
  }
}

}  // namespace
}  // namespace fusion::http
