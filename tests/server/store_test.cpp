// The embedded store: frame numbering under concurrent writers, the durable-write order, fake
// crashes between its steps (in a forked child that _exits), recovery of interrupted jobs with a
// bounded attempt counter, DELETE freeing files, and group commits (add_frames) across crashes.

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "server/store/store.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

nlohmann::json scan_spec() {
  return {
      {"intrinsics", {{"width", 8}, {"height", 8}, {"fx", 10}, {"fy", 10}, {"cx", 4}, {"cy", 4}}},
      {"depth_scale", 1000}};
}

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override { dir = test::fresh_temp_path("store-test"); }
  void TearDown() override { fs::remove_all(dir); }

  // Regular files under the scan's frames folder.
  std::size_t frame_files(Store&, const std::string& id) const {
    std::size_t n = 0;
    for (const auto& e : fs::directory_iterator(dir / "scans" / id / "frames"))
      n += e.is_regular_file();
    return n;
  }
  fs::path dir;
};

TEST_F(StoreTest, ConcurrentWritersNumberFramesWithoutGapsOrDuplicates) {
  Store s(dir);
  Record r = s.create_scan("c", scan_spec());
  constexpr int kThreads = 8, kEach = 12;
  std::vector<std::thread> threads;
  std::atomic<int> errors{0};
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      for (int i = 0; i < kEach; ++i) {
        try {
          s.add_frame(r.id, "depth" + std::to_string(t * 100 + i), "", "", t * 100 + i,
                      std::nullopt);
        } catch (...) {
          ++errors;
        }
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(errors, 0);
  auto frames = s.frames(r.id);
  ASSERT_EQ(frames.size(), std::size_t(kThreads * kEach));
  std::set<double> stamps;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(frames[i].index, std::int64_t(i));
    stamps.insert(frames[i].timestamp);
    EXPECT_TRUE(s.blobs().exists(frames[i].depth_key));
  }
  EXPECT_EQ(stamps.size(), frames.size());  // every upload landed exactly once
  EXPECT_EQ(s.get(Kind::Scan, r.id).frames, kThreads * kEach);
}

TEST_F(StoreTest, AFrameIsCommittedOnlyAfterItsFilesAreDurable) {
  Store s(dir);
  Record r = s.create_scan("order", scan_spec());
  std::vector<std::string> steps;
  s.set_step_hook([&](std::string_view step) { steps.emplace_back(step); });
  s.add_frame(r.id, "depth", "color", "png", 1.0, std::nullopt);
  // Depth, colour and the frame's metadata written and flushed as one batch, then the row.
  const std::vector<std::string> expected = {"write", "fsync", "fsync-dir", "commit",
                                             "committed"};
  EXPECT_EQ(steps, expected);
}

// A child process adds one frame and dies (_exit, no cleanup) just before `step`; the parent
// reopens the store as a restarted daemon would.
void crash_at(const fs::path& dir, const std::string& id, const std::string& step, int nth) {
  Store s(dir);
  int seen = 0;
  s.set_step_hook([&](std::string_view name) {
    if (name == step && ++seen == nth) ::_exit(42);
  });
  s.add_frame(id, "depth-bytes", "color-bytes", "jpg", 2.0, std::nullopt);
  ::_exit(0);  // the step was never reached
}

TEST_F(StoreTest, CrashBetweenAnyTwoStepsLosesNothingAcknowledgedAndLeavesNoStrays) {
  // "fast": the child is a fork at this point (the test has no other threads), so it sees this
  // directory and scan; "threadsafe" would re-run SetUp in the child and wipe them.
  GTEST_FLAG_SET(death_test_style, "fast");
  const std::vector<std::pair<std::string, int>> points = {
      {"write", 1}, {"fsync", 1}, {"fsync-dir", 1}, {"commit", 1}, {"committed", 1}};
  std::string id;
  {
    Store s(dir);
    id = s.create_scan("crash", scan_spec()).id;
    s.add_frame(id, "first", "", "", 1.0, std::nullopt);  // acknowledged before any crash
  }
  std::int64_t expected_frames = 1;
  for (const auto& [step, nth] : points) {
    SCOPED_TRACE(step + " #" + std::to_string(nth));
    EXPECT_EXIT(crash_at(dir, id, step, nth), ::testing::ExitedWithCode(42), "");
    // Only a crash after the commit has made the frame part of the scan.
    if (step == "committed") ++expected_frames;
    Store s(dir);
    s.recover();
    auto frames = s.frames(id);
    ASSERT_EQ(std::int64_t(frames.size()), expected_frames);
    EXPECT_EQ(s.get(Kind::Scan, id).frames, expected_frames);
    // Every file left is one a row refers to, and every referenced file is whole.
    std::size_t referenced = 0;
    for (const auto& f : frames) {
      ASSERT_TRUE(fs::exists(dir / f.depth_key));
      referenced += 2 + !f.color_key.empty();  // depth, metadata, colour
    }
    EXPECT_EQ(frame_files(s, id), referenced);
    EXPECT_EQ(s.read_blob(frames.front().depth_key), "first");
    if (expected_frames == 2) {
      EXPECT_EQ(s.read_blob(frames[1].depth_key), "depth-bytes");
      EXPECT_EQ(s.read_blob(frames[1].color_key), "color-bytes");
    }
  }
}

TEST_F(StoreTest, RestartRequeuesRunningJobsUntilTheAttemptsAreUsedUp) {
  StoreOptions o;
  o.max_attempts = 2;
  std::string id;
  {
    Store s(dir, o);
    id = s.create_scan("retry", scan_spec()).id;
    s.add_frame(id, "d", "", "", 0, std::nullopt);
    s.finish(id);
    auto claimed = s.claim_next();
    ASSERT_TRUE(claimed);
    EXPECT_EQ(claimed->id, id);
    EXPECT_EQ(claimed->attempts, 1);
    EXPECT_FALSE(s.claim_next());  // nothing else queued
  }
  {
    Store s(dir, o);  // "the process died" with the job running
    Recovery r = s.recover();
    EXPECT_EQ(r.requeued, 1);
    EXPECT_EQ(s.get(Kind::Scan, id).state, kQueued);
    auto again = s.claim_next();
    ASSERT_TRUE(again);
    EXPECT_EQ(again->attempts, 2);
  }
  {
    Store s(dir, o);  // died again: out of attempts
    Recovery r = s.recover();
    EXPECT_EQ(r.failed, 1);
    Record rec = s.get(Kind::Scan, id);
    EXPECT_EQ(rec.state, kFailed);
    EXPECT_NE(rec.error.find("2 times"), std::string::npos) << rec.error;
    EXPECT_FALSE(s.claim_next());
  }
}

TEST_F(StoreTest, StatesMoveOnlyForwardAndDeleteFreesTheFiles) {
  Store s(dir);
  Record r = s.create_scan("life", scan_spec());
  EXPECT_THROW(s.finish(r.id), Conflict);  // no frames yet
  s.add_frame(r.id, std::string(10000, 'd'), std::string(5000, 'c'), "png", 0, std::nullopt);
  s.finish(r.id);
  EXPECT_THROW(s.add_frame(r.id, "late", "", "", 0, std::nullopt), Conflict);
  EXPECT_EQ(frame_files(s, r.id), 3u);  // depth, colour, metadata: the refused frame left none
  EXPECT_THROW(s.finish(r.id), Conflict);
  s.cancel(Kind::Scan, r.id);
  EXPECT_THROW(s.cancel(Kind::Scan, r.id), Conflict);
  EXPECT_FALSE(s.claim_next());
  const fs::path rdir = dir / "scans" / r.id;
  std::uintmax_t bytes = 0;
  for (const auto& e : fs::recursive_directory_iterator(rdir))
    if (e.is_regular_file() && e.path().extension() == ".png") bytes += e.file_size();
  EXPECT_EQ(bytes, 15000u);  // the images as given
  s.remove(Kind::Scan, r.id);
  EXPECT_FALSE(fs::exists(rdir));
  EXPECT_THROW(s.get(Kind::Scan, r.id), NotFound);
  EXPECT_THROW(s.remove(Kind::Scan, r.id), NotFound);
  EXPECT_THROW(s.get(Kind::Scan, "../../etc/passwd"), std::invalid_argument);
}

TEST_F(StoreTest, ListingPagesInCreationOrderAndFiltersByState) {
  Store s(dir);
  std::vector<std::string> ids;
  for (int i = 0; i < 5; ++i) ids.push_back(s.create_scan("s" + std::to_string(i), scan_spec()).id);
  s.add_frame(ids[3], "d", "", "", 0, std::nullopt);
  s.finish(ids[3]);
  auto page1 = s.list(Kind::Scan, std::nullopt, 2, std::nullopt);
  ASSERT_EQ(page1.size(), 2u);
  EXPECT_EQ(page1[0].id, ids[0]);
  auto page2 = s.list(Kind::Scan, std::nullopt, 10, page1.back().id);
  ASSERT_EQ(page2.size(), 3u);
  EXPECT_EQ(page2[0].id, ids[2]);
  auto queued = s.list(Kind::Scan, kQueued, 10, std::nullopt);
  ASSERT_EQ(queued.size(), 1u);
  EXPECT_EQ(queued[0].id, ids[3]);
  EXPECT_TRUE(s.list(Kind::Mesh, std::nullopt, 10, std::nullopt).empty());
}

}  // namespace
}  // namespace fusion::store

namespace fusion::store {
namespace {

// A batch of three frames (add_frames, the stream route's group commit), crashing at `step`.
void crash_batch_at(const fs::path& dir, const std::string& id, const std::string& step) {
  Store s(dir);
  s.set_step_hook([&](std::string_view name) {
    if (name == step) ::_exit(42);
  });
  std::vector<Store::FrameInput> batch(3);
  for (int i = 0; i < 3; ++i) {
    batch[i].depth = "raw-" + std::to_string(i);
    batch[i].depth_extension = "raw";
    batch[i].color = i == 1 ? "" : "color-" + std::to_string(i);
    batch[i].color_extension = "png";
    batch[i].timestamp = 10 + i;
  }
  s.add_frames(id, batch);
  ::_exit(0);
}

TEST_F(StoreTest, GroupCommitIsAllOrNothingAcrossCrashesAndRefusedOnceFinished) {
  GTEST_FLAG_SET(death_test_style, "fast");
  std::string id;
  {
    Store s(dir);
    id = s.create_scan("batch", scan_spec()).id;
    s.add_frame(id, "first", "", "", 1.0, std::nullopt);
  }
  std::int64_t expected = 1;
  for (const std::string step : {"write", "fsync", "fsync-dir", "commit", "committed"}) {
    SCOPED_TRACE(step);
    EXPECT_EXIT(crash_batch_at(dir, id, step), ::testing::ExitedWithCode(42), "");
    if (step == "committed") expected += 3;
    Store s(dir);
    s.recover();
    auto frames = s.frames(id);
    ASSERT_EQ(std::int64_t(frames.size()), expected);
    // The first frame's depth and metadata + (3 depth + 2 colour + 3 metadata).
    EXPECT_EQ(frame_files(s, id), expected == 1 ? 2u : 10u);
    if (expected == 4) {
      for (int i = 0; i < 3; ++i) {
        EXPECT_EQ(frames[1 + i].index, 1 + i);
        EXPECT_EQ(fs::path(frames[1 + i].depth_key).extension(), ".raw");
        EXPECT_EQ(s.read_blob(frames[1 + i].depth_key), "raw-" + std::to_string(i));
        EXPECT_EQ(frames[1 + i].color_key.empty(), i == 1);
      }
    }
  }
  // Once finished, a batch is refused and leaves no files behind.
  Store s(dir);
  s.finish(id);
  std::vector<Store::FrameInput> late(2);
  for (auto& f : late) f.depth = "late";
  EXPECT_THROW(s.add_frames(id, late), Conflict);
  EXPECT_EQ(frame_files(s, id), 10u);
  EXPECT_EQ(s.get(Kind::Scan, id).frames, 4);
}

}  // namespace
}  // namespace fusion::store
