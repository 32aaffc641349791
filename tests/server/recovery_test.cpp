// Start-up recovery of a damaged store: a WAL lost after frames were acknowledged (a backup that
// copied fusiond.db without fusiond.db-wal) never deletes a file; files without rows go to the
// quarantine, or, beyond what a crash leaves, the store refuses to start and moves nothing. A
// damaged database refuses to open, and regular checkpoints keep fusiond.db close behind.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include "server/store/store.hpp"
#include "tests/server/scan_support.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

nlohmann::json spec() {
  return test::scan_request(test::small_intrinsics());
}

// File name -> bytes of every regular file under `root` but the database's own.
std::map<std::string, std::string> contents(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    const std::string name = e.path().filename().string();
    if (!e.is_regular_file() || name.rfind("fusiond.db", 0) == 0 || name == ".readyz") continue;
    out[name] = read_file(e.path());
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
  const auto before = contents(copy);
  ASSERT_EQ(before.size(), 18u);  // 12 depth + 6 colour
  Store s(copy, o);
  Recovery r = s.recover();
  EXPECT_EQ(r.quarantined_files, 18);
  EXPECT_EQ(r.quarantined_dirs, 0);
  EXPECT_EQ(s.get(Kind::Scan, id).frames, 0);  // the rows are what was lost
  EXPECT_EQ(contents(copy), before);            // every byte is still there
  ASSERT_FALSE(r.quarantine.empty());
  EXPECT_EQ(r.quarantine.rfind("quarantine/", 0), 0u) << r.quarantine;
  EXPECT_EQ(contents(copy / r.quarantine), before);
  EXPECT_EQ(s.last_recovery().quarantined_files, 18);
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
  ASSERT_EQ(before.size(), 6u);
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
  EXPECT_LE(r.quarantined_files, 8);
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
