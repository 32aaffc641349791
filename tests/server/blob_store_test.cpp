// The blob store's contract, on the directory backend (the one a single node and a shared
// NFS / ReadWriteMany volume use) and on the S3 backend against s3rver (skipped where node or
// s3rver are missing): put and read back, streamed reads, listing by prefix and by child,
// removal, the quarantine's move, batches, and keys that could leave the root refused.

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "server/store/dir_blobs.hpp"
#include "server/store/s3_blobs.hpp"
#include "server/store/types.hpp"
#include "tests/server/s3_server.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> sorted(std::vector<std::string> v) {
  std::sort(v.begin(), v.end());
  return v;
}

class BlobStoreTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    dir = test::fresh_temp_path("blobs");
    if (GetParam() == "s3") {
      std::string why;
      test::S3Server* server = test::S3Server::shared(&why);
      if (!server) GTEST_SKIP() << "no S3 server for this test: " << why;
      s3::Config c = server->config("t" + random_hex(8) + "/");
      c.read_bytes = 64u << 10;  // reads of several ranged GETs in the tests below
      blobs = std::make_unique<S3BlobStore>(c);
    } else {
      blobs = std::make_unique<DirBlobStore>(dir);
    }
  }
  void TearDown() override {
    blobs.reset();
    fs::remove_all(dir);
  }
  fs::path dir;
  std::unique_ptr<BlobStore> blobs;
};

TEST_P(BlobStoreTest, PutReadListAndRemoveByKey) {
  const std::string id = random_hex(16), other = random_hex(16);
  blobs->put(frame_key(id, "a.depth.png"), "depth");
  blobs->put(frame_key(id, "a.color.jpg"), std::string(100000, 'c'));
  blobs->put(output_key(Kind::Scan, id, "mesh-raw.ply"), "ply");
  blobs->put(frame_key(other, "b.depth.raw"), "raw");
  EXPECT_EQ(blobs->read(frame_key(id, "a.depth.png")), "depth");
  auto in = blobs->open(frame_key(id, "a.color.jpg"));
  std::string first(10, '\0');
  in->read(first.data(), 10);
  EXPECT_EQ(first, std::string(10, 'c'));  // streamed: read as consumed
  EXPECT_TRUE(blobs->exists(output_key(Kind::Scan, id, "mesh-raw.ply")));
  EXPECT_FALSE(blobs->exists(output_key(Kind::Scan, id, "preview.png")));
  EXPECT_THROW(blobs->read(output_key(Kind::Scan, id, "preview.png")), NotFound);
  EXPECT_EQ(sorted(blobs->list(record_prefix(Kind::Scan, id))),
            sorted({frame_key(id, "a.color.jpg"), frame_key(id, "a.depth.png"),
                    output_key(Kind::Scan, id, "mesh-raw.ply")}));
  EXPECT_EQ(sorted(blobs->children("scans/")), sorted({id, other}));
  blobs->put(frame_key(id, "a.depth.png"), "replaced");
  EXPECT_EQ(blobs->read(frame_key(id, "a.depth.png")), "replaced");
  blobs->remove(frame_key(id, "a.depth.png"));
  blobs->remove(frame_key(id, "a.depth.png"));  // absent: nothing
  EXPECT_FALSE(blobs->exists(frame_key(id, "a.depth.png")));
  blobs->remove_prefix(record_prefix(Kind::Scan, id));
  EXPECT_TRUE(blobs->list(record_prefix(Kind::Scan, id)).empty());
  EXPECT_EQ(blobs->read(frame_key(other, "b.depth.raw")), "raw");
  EXPECT_GE(blobs->bytes_stored(), 3u);
  EXPECT_FALSE(blobs->check_writable());
}

TEST_P(BlobStoreTest, ABatchIsWholeAfterOneFlushAndMovesNeverDelete) {
  const std::string id = random_hex(16);
  std::vector<std::string> steps;
  blobs->set_step_hook([&](std::string_view s) { steps.emplace_back(s); });
  const std::string a = frame_key(id, "1.depth.raw"), b = frame_key(id, "1.color.png");
  blobs->put_batch({{a, "one"}, {b, "two"}});
  // A directory writes every file, then flushes once; S3 acknowledges each PUT when durable.
  const std::vector<std::string> expected =
      GetParam() == "s3" ? std::vector<std::string>{"write", "write"}
                         : std::vector<std::string>{"write", "fsync", "fsync-dir"};
  EXPECT_EQ(steps, expected);
  blobs->set_step_hook({});
  EXPECT_EQ(blobs->read(a), "one");
  EXPECT_EQ(blobs->read(b), "two");
  // A batch with a key that exists already fails and leaves none of its new blobs.
  const std::string c = frame_key(id, "2.depth.raw");
  EXPECT_THROW(blobs->put_batch({{c, "three"}, {a, "again"}}), std::runtime_error);
  EXPECT_FALSE(blobs->exists(c));
  EXPECT_EQ(blobs->read(a), "one");
  blobs->move(b, "quarantine/1");
  EXPECT_FALSE(blobs->exists(b));
  EXPECT_EQ(blobs->read("quarantine/1/" + b), "two");
  blobs->move(record_prefix(Kind::Scan, id), "quarantine/1");
  EXPECT_EQ(blobs->read("quarantine/1/" + a), "one");
  EXPECT_EQ(blobs->children("quarantine/"), std::vector<std::string>{"1"});
}

TEST_P(BlobStoreTest, AnOpenedBlobHasItsSizeAndSeeksForwardAndBack) {
  std::string bytes(300000, '\0');  // more than four of the S3 reads' 64 KiB ranges
  for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>((i * 7919) >> 5);
  const std::string key = output_key(Kind::Scan, random_hex(16), "mesh-raw.ply");
  blobs->put(key, bytes);
  BlobReader blob = blobs->open_sized(key);
  EXPECT_EQ(blob.size, bytes.size());
  std::istream& in = *blob.stream;
  const auto read_at = [&](std::streamoff at, std::size_t n) {
    in.seekg(at);
    std::string got(n, '\0');
    in.read(got.data(), std::streamsize(n));
    got.resize(std::size_t(in.gcount()));
    return got;
  };
  EXPECT_EQ(read_at(200000, 5000), bytes.substr(200000, 5000));  // ahead, across a range's end
  EXPECT_EQ(read_at(10, 100), bytes.substr(10, 100));             // back
  EXPECT_EQ(read_at(150, 70000), bytes.substr(150, 70000));       // on from inside a range
  EXPECT_EQ(std::streamoff(in.tellg()), 70150);
  EXPECT_EQ(read_at(299990, 100), bytes.substr(299990));          // the end
  in.clear();
  in.seekg(0);
  const std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_TRUE(all == bytes);
  EXPECT_THROW(blobs->open_sized(key + ".missing"), NotFound);
  blobs->put(key, "");
  EXPECT_EQ(blobs->open_sized(key).size, 0u);
}

TEST_P(BlobStoreTest, KeysThatCouldLeaveTheRootAreRefused) {
  for (const std::string key : {"../x", "scans/../../etc/passwd", "/etc/passwd", "scans//x", ""})
    EXPECT_THROW(blobs->put(key, "x"), std::invalid_argument) << key;
  EXPECT_THROW(record_prefix(Kind::Scan, "../../etc"), std::invalid_argument);
}

INSTANTIATE_TEST_SUITE_P(Backends, BlobStoreTest, ::testing::Values("directory", "s3"),
                         [](const auto& info) { return info.param; });

}  // namespace
}  // namespace fusion::store
