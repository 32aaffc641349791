// Start-up recovery of a damaged store: a WAL lost after frames were acknowledged (a backup that
// copied fusiond.db without fusiond.db-wal) never deletes a file; files without rows go to the
// quarantine, or, beyond what a crash leaves, the store refuses to start and moves nothing. A
// damaged database refuses to open, and regular checkpoints keep fusiond.db close behind.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "server/store/store.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

nlohmann::json spec() {
  return test::scan_request(test::small_intrinsics());
}

// "<folder>/<file name>" -> bytes of every regular file under `root` but the database's own
// ("frames/<token>.depth.png", "<scan id>/scan.json": the same wherever the quarantine put them).
std::map<std::string, std::string> contents(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    const std::string name = e.path().filename().string();
    if (!e.is_regular_file() || name.rfind("fusiond.db", 0) == 0 || name == ".readyz") continue;
    out[e.path().parent_path().filename().string() + "/" + name] = read_file(e.path());
  }
  return out;
}

// A copy of the data directory without fusiond.db-wal and -shm, taken while the store is open.
void copy_without_wal(const fs::path& from, const fs::path& to) {
  fs::create_directories(to);
  for (const auto& e : fs::recursive_directory_iterator(from)) {
    const fs::path rel = fs::relative(e.path(), from);
    const std::string name = e.path().filename().string();
    if (name == "fusiond.db-wal" || name == "fusiond.db-shm") continue;
    if (e.is_directory())
      fs::create_directories(to / rel);
    else
      fs::copy_file(e.path(), to / rel);
  }
}

class RecoveryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = test::fresh_temp_path("recovery");
    copy = test::fresh_temp_path("recovery-copy");
  }
  void TearDown() override {
    fs::remove_all(dir);
    fs::remove_all(copy);
  }
  fs::path dir, copy;
};

TEST_F(RecoveryTest, LostWalAfterAcknowledgedFramesQuarantinesEveryFileAndDeletesNone) {
  StoreOptions o;
  o.checkpoint_every_commits = 0;  // SQLite's 1000 pages: the frames' rows stay in the WAL
  std::string id;
  {
    Store s(dir, o);
    id = s.create_scan("wal", spec()).id;
    s.checkpoint();  // the scan's row reached fusiond.db, its frames' rows will not
    for (int i = 0; i < 12; ++i)
      s.add_frame(id, "depth-" + std::to_string(i), i % 2 ? "color-" + std::to_string(i) : "",
                  "png", i, std::nullopt);
    ASSERT_EQ(s.frames(id).size(), 12u);
    copy_without_wal(dir, copy);
  }
  auto before = contents(copy);
  ASSERT_EQ(before.size(), 31u);  // 12 depth + 6 colour + 12 metadata + the scan's scan.json
  Store s(copy, o);
  Recovery r = s.recover();
  EXPECT_EQ(r.quarantined_files, 30);
  EXPECT_EQ(r.quarantined_dirs, 0);
  EXPECT_EQ(s.get(Kind::Scan, id).frames, 0);  // the rows are what was lost
  EXPECT_EQ(contents(copy), before);            // every byte is still there
  ASSERT_FALSE(r.quarantine.empty());
  EXPECT_EQ(r.quarantine.rfind("quarantine/", 0), 0u) << r.quarantine;
  before.erase(id + "/scan.json");  // its row survived: it stays with the scan
  EXPECT_EQ(contents(copy / r.quarantine), before);
  EXPECT_EQ(s.last_recovery().quarantined_files, 30);
}

TEST_F(RecoveryTest, MoreUnknownDirectoriesThanACrashLeavesRefuseToStartAndMoveNothing) {
  StoreOptions o;
  o.checkpoint_every_commits = 0;
  {
    Store s(dir, o);
    for (int i = 0; i < 6; ++i) {
      // append, not "s" + std::to_string(i): GCC 12 warns (-Wrestrict, a false positive) on "s" + string&&.
      const std::string n = std::to_string(i);
      auto id = s.create_scan(std::string("s").append(n), spec()).id;
      s.add_frame(id, std::string("d").append(n), "", "", 0, std::nullopt);
    }
    copy_without_wal(dir, copy);  // no row of any scan reached fusiond.db
  }
  const auto before = contents(copy);
  ASSERT_EQ(before.size(), 18u);  // per scan: scan.json, a depth image, its metadata
  {
    Store s(copy, o);
    try {
      s.recover();
      FAIL() << "recover() started on a store whose rows are gone";
    } catch (const StoreMismatch& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("6 record directories"), std::string::npos) << m;
      EXPECT_NE(m.find((fs::canonical(copy) / "quarantine").string()), std::string::npos) << m;
      EXPECT_NE(m.find("--quarantine-unknown"), std::string::npos) << m;
    }
    EXPECT_EQ(contents(copy), before);
    EXPECT_FALSE(fs::exists(copy / "quarantine"));
  }
  o.quarantine_any = true;  // the operator's --quarantine-unknown yes
  Store s(copy, o);
  Recovery r = s.recover();
  EXPECT_EQ(r.quarantined_dirs, 6);
  EXPECT_EQ(contents(copy), before);
  EXPECT_EQ(contents(copy / r.quarantine / "scans"), before);
  EXPECT_TRUE(fs::is_empty(copy / "scans"));
}

TEST_F(RecoveryTest, QuarantinedFramesGoBackInOrderWithTimestampsAndPosesAndFinish) {
  StoreOptions o;
  o.checkpoint_every_commits = 0;
  std::string id;
  std::vector<FrameRecord> original;
  {
    Store s(dir, o);
    id = s.create_scan("wal", spec()).id;
    s.checkpoint();
    for (int i = 0; i < 12; ++i) {
      std::optional<proto::Pose> pose;
      if (i % 3 == 0) {
        pose = proto::Pose{};
        for (int j = 0; j < 16; ++j) (*pose)[j] = j % 5 == 0 ? 1.0 : 0.0;
        (*pose)[3] = 0.1 * i;  // x translation
      }
      // Timestamps not in upload order: the order comes from the metadata, not from them.
      s.add_frame(id, "depth-" + std::to_string(i), i % 2 ? "color-" + std::to_string(i) : "",
                  "jpg", 100.0 - i * 0.25, pose);
    }
    original = s.frames(id);
    copy_without_wal(dir, copy);
  }
  Store s(copy, o);
  const Recovery r = s.recover();
  ASSERT_EQ(r.quarantined_files, 30);
  ASSERT_EQ(s.get(Kind::Scan, id).frames, 0);
  const std::vector<Reimported> back = s.reimport_quarantine();
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].id, id);
  EXPECT_EQ(back[0].quarantine, r.quarantine);
  EXPECT_FALSE(back[0].recreated);  // its row survived
  EXPECT_EQ(back[0].frames, 12);
  EXPECT_EQ(back[0].left, 0) << back[0].note;
  const std::vector<FrameRecord> now = s.frames(id);
  ASSERT_EQ(now.size(), 12u);
  for (std::size_t i = 0; i < now.size(); ++i) {
    EXPECT_EQ(now[i].index, original[i].index);
    EXPECT_EQ(now[i].timestamp, original[i].timestamp);
    EXPECT_TRUE(now[i].pose == original[i].pose) << i;
    EXPECT_EQ(s.read_blob(now[i].depth_key), "depth-" + std::to_string(i));
    EXPECT_EQ(now[i].color_key.empty(), i % 2 == 0);
    if (i % 2) {
      EXPECT_EQ(s.read_blob(now[i].color_key), "color-" + std::to_string(i));
    }
  }
  EXPECT_TRUE(contents(copy / r.quarantine).empty());
  // Nothing without a row is left behind, and nothing comes back twice.
  EXPECT_EQ(s.recover().quarantined_files, 0);
  EXPECT_TRUE(s.reimport_quarantine().empty());
  EXPECT_EQ(s.finish(id).state, kQueued);
}

TEST_F(RecoveryTest, ScansWhoseRowsWereLostAreMadeAgainFromTheirScanJson) {
  StoreOptions o;
  o.checkpoint_every_commits = 0;
  std::map<std::string, std::string> names;  // id -> name
  {
    Store s(dir, o);
    for (int i = 0; i < 6; ++i) {
      const std::string n = std::to_string(i);
      auto id = s.create_scan(std::string("scan ").append(n), spec()).id;
      names[id] = std::string("scan ").append(n);
      for (int f = 0; f < 3; ++f)
        s.add_frame(id, std::string("d").append(n).append(std::to_string(f)), "", "", f,
                    std::nullopt);
    }
    copy_without_wal(dir, copy);
  }
  o.quarantine_any = true;
  Store s(copy, o);
  ASSERT_EQ(s.recover().quarantined_dirs, 6);
  ASSERT_TRUE(s.list(Kind::Scan, std::nullopt, 100, {}).empty());
  const std::vector<Reimported> back = s.reimport_quarantine();
  ASSERT_EQ(back.size(), 6u);
  for (const Reimported& b : back) {
    EXPECT_TRUE(b.recreated) << b.id;
    EXPECT_EQ(b.frames, 3);
    EXPECT_EQ(b.left, 0) << b.note;
  }
  ASSERT_EQ(s.list(Kind::Scan, std::nullopt, 100, {}).size(), 6u);
  for (const auto& [id, name] : names) {
    const Record rec = s.get(Kind::Scan, id);
    EXPECT_EQ(rec.name, name);
    EXPECT_EQ(rec.spec, spec());
    EXPECT_EQ(rec.state, kReceiving);
    ASSERT_EQ(rec.frames, 3);
    const auto frames = s.frames(id);
    EXPECT_EQ(s.read_blob(frames[2].depth_key), std::string("d").append(name.substr(5)) + "2");
    EXPECT_EQ(frames[2].timestamp, 2.0);
    EXPECT_EQ(s.finish(id).state, kQueued);
  }
  EXPECT_EQ(s.recover().quarantined_dirs, 0);
}

TEST_F(RecoveryTest, WhatCannotGoBackIsReportedAndStaysInTheQuarantine) {
  StoreOptions o;
  o.checkpoint_every_commits = 0;
  std::string kept, lost, done;
  {
    Store s(dir, o);
    kept = s.create_scan("kept", spec()).id;
    done = s.create_scan("done", spec()).id;
    s.add_frame(done, "d", "", "", 0, std::nullopt);
    s.finish(done);
    s.checkpoint();  // both rows reach fusiond.db; what follows stays in the WAL
    lost = s.create_scan("lost", spec()).id;
    s.add_frame(lost, "l", "", "", 0, std::nullopt);
    s.add_frame(kept, "k0", "", "", 0, std::nullopt);
    s.add_frame(kept, "k1", "", "", 1, std::nullopt);
    copy_without_wal(dir, copy);
  }
  // A file without a row in a scan that has been finished.
  std::ofstream(copy / "scans" / done / "frames" / "stray.depth.png") << "s";
  Store s(copy, o);
  const Recovery r = s.recover();
  ASSERT_EQ(r.quarantined_dirs, 1);  // the lost scan
  ASSERT_GE(r.quarantined_files, 5);  // kept's k0, k1 (+ metadata), the stray
  const fs::path q = copy / r.quarantine / "scans";
  // Without its description the lost scan cannot be made again; without its metadata one of
  // kept's frames cannot be placed; a finished scan takes no frames.
  fs::remove(q / lost / "scan.json");
  for (const auto& e : fs::directory_iterator(q / kept / "frames"))
    if (e.path().filename().string().find(".meta.json") != std::string::npos) {
      fs::remove(e.path());
      break;
    }
  std::map<std::string, Reimported> by_id;
  for (const Reimported& b : s.reimport_quarantine()) by_id[b.id] = b;
  ASSERT_EQ(by_id.size(), 3u);
  EXPECT_EQ(by_id[lost].frames, 0);
  EXPECT_EQ(by_id[lost].left, 2);
  EXPECT_NE(by_id[lost].note.find("no row and no scan.json"), std::string::npos);
  EXPECT_EQ(by_id[kept].frames, 1);
  EXPECT_EQ(by_id[kept].left, 1);
  EXPECT_NE(by_id[kept].note.find("1 frames without complete metadata"), std::string::npos)
      << by_id[kept].note;
  EXPECT_EQ(s.get(Kind::Scan, kept).frames, 1);
  EXPECT_EQ(by_id[done].frames, 0);
  EXPECT_EQ(by_id[done].left, 1);
  EXPECT_NE(by_id[done].note.find("is queued"), std::string::npos) << by_id[done].note;
  EXPECT_TRUE(fs::exists(q / lost / "frames"));
  EXPECT_TRUE(fs::exists(q / done / "frames" / "stray.depth.png"));
  EXPECT_FALSE(s.list(Kind::Scan, std::nullopt, 100, {}).empty());
  EXPECT_THROW(s.get(Kind::Scan, lost), NotFound);
}

TEST_F(RecoveryTest, RegularCheckpointsKeepTheDatabaseFileCloseBehind) {
  StoreOptions o;
  o.checkpoint_every_commits = 8;
  std::string id;
  {
    Store s(dir, o);
    id = s.create_scan("cp", spec()).id;
    for (int i = 0; i < 20; ++i)
      s.add_frame(id, std::string("d").append(std::to_string(i)), "", "", i, std::nullopt);
    EXPECT_GE(s.checkpoints(), 2u);
    copy_without_wal(dir, copy);
  }
  StoreOptions lenient;
  lenient.quarantine_any = true;
  Store s(copy, lenient);
  Recovery r = s.recover();
  // At most 8 commits (frames) behind: the rest of the scan is in fusiond.db itself.
  EXPECT_GE(s.get(Kind::Scan, id).frames, 20 - 8);
  EXPECT_LE(r.quarantined_files, 2 * 8);  // a depth image and its metadata per frame
}

TEST_F(RecoveryTest, ADamagedDatabaseRefusesToOpenNamingIt) {
  {
    Store s(dir);
    for (int i = 0; i < 40; ++i) s.create_scan("scan number " + std::to_string(i), spec());
  }
  ASSERT_GE(fs::file_size(dir / "fusiond.db"), 3u * 4096);
  {
    std::fstream f(dir / "fusiond.db", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(4096);  // page 2 onwards: the tables, not the header
    const std::string junk(4096, '\x5a');
    f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
  }
  try {
    Store s(dir);
    s.recover();
    FAIL() << "opened a damaged database";
  } catch (const StoreMismatch& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("fusiond.db"), std::string::npos) << m;
    EXPECT_NE(m.find("damaged"), std::string::npos) << m;
  }
  EXPECT_TRUE(fs::exists(dir / "scans"));
}

}  // namespace
}  // namespace fusion::store
