// The record store's contract, run against both backends (SQLite, and PostgreSQL in a
// throwaway cluster): states, frame numbering under concurrent writers, claims that hand every
// job to exactly one of many concurrent workers (SKIP LOCKED), lease expiry and takeover with
// attempts counted, fencing (a worker that lost its lease can change nothing), and the schema
// version. PostgreSQL only: reconnecting after a server restart, and clear errors for bad URLs.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "server/store/dir_blobs.hpp"
#include "server/store/postgres_records.hpp"
#include "server/store/sqlite_records.hpp"
#include "server/store/store.hpp"
#include "tests/server/pg_cluster.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

class RecordStoreTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    dir = test::fresh_temp_path("records");
    fs::create_directories(dir);
    if (GetParam() == "postgresql") {
      std::string why;
      cluster = test::PgCluster::shared(&why);
      if (!cluster) GTEST_SKIP() << "no PostgreSQL for this test: " << why;
      url = cluster->fresh_database();
    }
    records = open();
  }
  void TearDown() override {
    records.reset();
    fs::remove_all(dir);
  }
  std::unique_ptr<RecordStore> open() {
    if (GetParam() == "postgresql")
      return std::make_unique<PostgresRecordStore>(url, PostgresRecordStore::Options{});
    return std::make_unique<SqliteRecordStore>(dir / "fusiond.db", SqliteRecordStore::Options{});
  }
  Record scan(State state = kReceiving) {
    Record r;
    r.id = random_hex(16);
    r.kind = Kind::Scan;
    r.name = std::string("s");
    r.state = state;
    r.stage = std::string(state == kQueued ? "queued" : "");
    r.spec = {{"depth_scale", 1000}};
    r.created = r.updated = now_s();
    records->insert(r);
    return r;
  }
  FrameRow frame(double t) {
    FrameRow f;
    f.timestamp = t;
    f.depth_name = random_hex(8) + ".depth.png";
    return f;
  }

  fs::path dir;
  test::PgCluster* cluster = nullptr;
  std::string url;
  std::unique_ptr<RecordStore> records;
};

TEST_P(RecordStoreTest, StatesMoveOnlyForwardAndListingPagesInOrder) {
  Record a = scan(), b = scan();
  EXPECT_THROW(records->finish(a.id), Conflict);  // no frames
  EXPECT_EQ(records->add_frames(a.id, {frame(0), frame(1)}), 2);
  EXPECT_EQ(records->finish(a.id).state, kQueued);
  EXPECT_THROW(records->add_frames(a.id, {frame(2)}), Conflict);
  EXPECT_THROW(records->add_frames(random_hex(16), {frame(2)}), NotFound);
  auto all = records->list(Kind::Scan, std::nullopt, 10, std::nullopt);
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].id, a.id);
  EXPECT_EQ(records->list(Kind::Scan, std::nullopt, 10, a.id).at(0).id, b.id);
  EXPECT_EQ(records->list(Kind::Scan, kQueued, 10, std::nullopt).size(), 1u);
  EXPECT_TRUE(records->list(Kind::Mesh, std::nullopt, 10, std::nullopt).empty());
  EXPECT_EQ(records->cancel(Kind::Scan, a.id).state, kCancelled);
  EXPECT_THROW(records->cancel(Kind::Scan, a.id), Conflict);
  EXPECT_THROW(records->retry(Kind::Scan, a.id), Conflict);
  EXPECT_EQ(records->count_by_state(Kind::Scan)[kCancelled], 1);
  EXPECT_EQ(records->count_by_state(Kind::Scan)[kReceiving], 1);
  records->remove(Kind::Scan, a.id);
  EXPECT_FALSE(records->find(a.id));
  EXPECT_TRUE(records->frames(a.id).empty());
  EXPECT_THROW(records->remove(Kind::Scan, a.id), NotFound);
  EXPECT_FALSE(records->check_writable()) << *records->check_writable();
}

TEST_P(RecordStoreTest, ConcurrentWritersNumberFramesWithoutGapsOrDuplicates) {
  Record r = scan();
  constexpr int kThreads = 6, kEach = 10;
  std::vector<std::thread> threads;
  std::atomic<int> errors{0};
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      for (int i = 0; i < kEach; ++i) try {
          records->add_frames(r.id, {frame(t * 100 + i)});
        } catch (...) {
          ++errors;
        }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(errors, 0);
  auto frames = records->frames(r.id);
  ASSERT_EQ(frames.size(), std::size_t(kThreads * kEach));
  std::set<double> stamps;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(frames[i].index, std::int64_t(i));
    stamps.insert(frames[i].timestamp);
  }
  EXPECT_EQ(stamps.size(), frames.size());
  EXPECT_EQ(records->find(r.id)->frames, kThreads * kEach);
}

TEST_P(RecordStoreTest, ConcurrentClaimsTakeEveryJobExactlyOnce) {
  constexpr int kJobs = 120, kWorkers = 8;
  std::set<std::string> ids;
  for (int i = 0; i < kJobs; ++i) ids.insert(scan(kQueued).id);
  std::mutex m;
  std::map<std::string, int> claimed;
  std::atomic<int> completed{0}, errors{0};
  std::vector<std::thread> workers;
  for (int w = 0; w < kWorkers; ++w)
    workers.emplace_back([&, w] {
      for (;;) {
        std::optional<Record> job;
        try {
          job = records->claim(std::string("w").append(std::to_string(w)), 60, 3);
        } catch (const std::exception& e) {
          ++errors;  // SQLite: a busy timeout would show here
          continue;
        }
        if (!job) return;
        {
          std::lock_guard lock(m);
          ++claimed[job->id];
        }
        if (records->complete({job->id, job->lease}, {{"ok", true}})) ++completed;
      }
    });
  for (auto& t : workers) t.join();
  EXPECT_EQ(errors, 0);
  EXPECT_EQ(completed, kJobs);
  ASSERT_EQ(claimed.size(), ids.size());
  for (const auto& [id, n] : claimed) {
    EXPECT_TRUE(ids.count(id));
    EXPECT_EQ(n, 1) << id;
  }
  EXPECT_EQ(records->count_by_state(Kind::Scan)[kDone], kJobs);
}

TEST_P(RecordStoreTest, AnExpiredLeaseIsTakenOverAndTheOldHolderIsFencedOut) {
  Record r = scan(kQueued);
  auto first = records->claim("a", 0.3, 3);
  ASSERT_TRUE(first);
  EXPECT_EQ(first->attempts, 1);
  const JobLease old{first->id, first->lease};
  EXPECT_TRUE(records->renew(old, 0.3));
  EXPECT_FALSE(records->claim("b", 0.3, 3));  // held: nothing to take
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  auto second = records->claim("b", 30, 3);  // "a" died: its lease ran out
  ASSERT_TRUE(second);
  EXPECT_EQ(second->id, r.id);
  EXPECT_EQ(second->attempts, 2);
  EXPECT_GT(second->lease, first->lease);
  const JobLease now{second->id, second->lease};
  // The old holder wakes up: it can neither renew, report, fail, requeue nor complete.
  EXPECT_FALSE(records->renew(old, 30));
  EXPECT_FALSE(records->set_progress(old, "stale", 0.5));
  EXPECT_FALSE(records->still_running(old));
  EXPECT_FALSE(records->fail(old, "late failure"));
  EXPECT_FALSE(records->requeue(old));
  EXPECT_FALSE(records->complete(old, {{"by", "a"}}));
  EXPECT_TRUE(records->still_running(now));
  EXPECT_TRUE(records->set_progress(now, "meshing", 0.8));
  EXPECT_TRUE(records->complete(now, {{"by", "b"}}));
  EXPECT_FALSE(records->complete(now, {{"by", "b again"}}));  // done once
  Record done = *records->find(r.id);
  EXPECT_EQ(done.state, kDone);
  EXPECT_EQ(done.stats["by"], "b");
  EXPECT_EQ(done.attempts, 2);
  EXPECT_TRUE(done.error.empty());
}

TEST_P(RecordStoreTest, AJobWhoseWorkersKeepDyingFailsAfterMaxAttempts) {
  Record r = scan(kQueued);
  ASSERT_TRUE(records->claim("a", 0.2, 2));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(records->claim("b", 0.2, 2));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_FALSE(records->claim("c", 0.2, 2));
  Record failed = *records->find(r.id);
  EXPECT_EQ(failed.state, kFailed);
  EXPECT_NE(failed.error.find("2 times"), std::string::npos) << failed.error;
  EXPECT_EQ(records->retry(Kind::Scan, r.id).attempts, 0);
  auto again = records->claim("c", 30, 2);
  ASSERT_TRUE(again);
  EXPECT_TRUE(records->requeue({again->id, again->lease}));  // a clean stop uses no attempt
  EXPECT_EQ(records->find(r.id)->attempts, 0);
}

TEST_P(RecordStoreTest, ReopeningKeepsTheSchemaAndTheRecords) {
  Record r = scan();
  records->add_frames(r.id, {frame(1)});
  records.reset();
  records = open();  // migrations are idempotent: version 2 stays
  EXPECT_EQ(records->find(r.id)->frames, 1);
  EXPECT_EQ(records->frame_names()[r.id].size(), 1u);
  EXPECT_EQ(records->ids().count(r.id), 1u);
}

INSTANTIATE_TEST_SUITE_P(Backends, RecordStoreTest, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

class PostgresTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string why;
    cluster = test::PgCluster::shared(&why);
    if (!cluster) GTEST_SKIP() << "no PostgreSQL for this test: " << why;
  }
  test::PgCluster* cluster = nullptr;
};

TEST_F(PostgresTest, BadOrUnreachableUrlsAreClearErrors) {
  try {
    PostgresRecordStore s("postgresql://fusiond@127.0.0.1:1/none", {});
    FAIL() << "connected to port 1";
  } catch (const Unavailable& e) {
    EXPECT_NE(std::string(e.what()).find("cannot connect"), std::string::npos) << e.what();
  }
  EXPECT_THROW(PostgresRecordStore("postgresql://[bad", {}), Unavailable);
  EXPECT_THROW(open_store("/tmp", "mysql://x", "", {}), std::invalid_argument);
}

TEST_F(PostgresTest, ARestartedServerIsReconnectedToAndNothingIsLost) {
  const std::string url = cluster->fresh_database();
  PostgresRecordStore::Options o;
  o.retry_s = 1.5;
  PostgresRecordStore s(url, o);
  Record r;
  r.id = random_hex(16);
  r.state = kQueued;
  r.spec = nlohmann::json::object();
  r.created = r.updated = now_s();
  s.insert(r);
  cluster->restart();
  // The pooled connection is dead; the next call reconnects and succeeds.
  auto job = s.claim("w", 30, 3);
  ASSERT_TRUE(job);
  EXPECT_EQ(job->id, r.id);
  EXPECT_GE(s.reconnects(), 1);
  cluster->stop();
  EXPECT_THROW(s.complete({job->id, job->lease}, {}), Unavailable);  // down: an error, no crash
  EXPECT_TRUE(s.check_writable().has_value());
  cluster->start();
  EXPECT_TRUE(s.complete({job->id, job->lease}, {}));
  EXPECT_EQ(s.find(r.id)->state, kDone);
}

TEST_F(PostgresTest, CallsDuringARestartWaitForTheServerInsteadOfFailing) {
  PostgresRecordStore s(cluster->fresh_database(), {});  // retry_s 5
  std::thread restart([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    cluster->restart();
  });
  int errors = 0;
  std::set<std::string> ids;
  for (auto t0 = std::chrono::steady_clock::now();
       std::chrono::steady_clock::now() - t0 < std::chrono::seconds(2);) {
    Record r;
    r.id = random_hex(16);
    r.spec = nlohmann::json::object();
    try {
      s.insert(r);
      ids.insert(r.id);
    } catch (const std::exception& e) {
      ++errors;
      ADD_FAILURE() << e.what();
    }
  }
  restart.join();
  EXPECT_EQ(errors, 0);
  EXPECT_GE(s.reconnects(), 1);
  for (const auto& id : ids) EXPECT_TRUE(s.find(id)) << id;  // every acknowledged insert is there
}

TEST_F(PostgresTest, TheHeartbeatKeepsALongJobsLeaseAndAnotherNodeWaits) {
  const std::string url = cluster->fresh_database();
  StoreOptions o;
  o.lease_s = 0.6;
  const fs::path dir = test::fresh_temp_path("pg-blobs");
  Store a(std::make_unique<PostgresRecordStore>(url, PostgresRecordStore::Options{}),
          std::make_unique<DirBlobStore>(dir), o);
  Store b(std::make_unique<PostgresRecordStore>(url, PostgresRecordStore::Options{}),
          std::make_unique<DirBlobStore>(dir), o);
  Record scan = a.create_scan("long", {{"depth_scale", 1000}});
  a.add_frame(scan.id, "d", "", "", 0, std::nullopt);
  a.finish(scan.id);
  auto job = a.claim_next();
  ASSERT_TRUE(job);
  // Three lease periods without a word from the job itself: the heartbeat renews it.
  for (int i = 0; i < 6; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_FALSE(b.claim_next());
  }
  EXPECT_GE(a.lease_renewals(), 3u);
  EXPECT_TRUE(a.still_running(*job));
  EXPECT_TRUE(a.complete(*job, {}));
  EXPECT_EQ(b.get(Kind::Scan, scan.id).state, kDone);
  EXPECT_EQ(a.recover().requeued, 0);  // shared records: start-up leaves others' jobs alone
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fusion::store
