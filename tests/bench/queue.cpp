// bench_queue: the job queue's own overhead, without any GPU work. Trivial jobs are queued,
// then 4 worker threads claim and complete them until none is left (each claim one
// transaction, each completion one fenced update), against PostgreSQL on loopback (a
// throwaway cluster, fsync on) and, as the baseline, the single-node SQLite store (WAL,
// synchronous=FULL) in the same run. Then the lease takeover: a worker claims with
// --lease-s 1 and dies (stops renewing); how long until another worker's claim takes it over.
// Prints one JSON object per line.

#include <libpq-fe.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/store/postgres_records.hpp"
#include "server/store/sqlite_records.hpp"
#include "tests/server/pg_cluster.hpp"

namespace {

using namespace fusion;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

void queue(store::RecordStore& r, int n) {
  for (int i = 0; i < n; ++i) {
    store::Record rec;
    rec.id = store::random_hex(16);
    rec.kind = store::Kind::Mesh;
    rec.state = store::kQueued;
    rec.stage = "queued";
    rec.spec = nlohmann::json::object();
    rec.created = rec.updated = store::now_s();
    r.insert(rec);
  }
}

// The most server connections `count` saw while `busy` held, sampled every 10 ms.
class ConnectionSampler {
 public:
  explicit ConnectionSampler(std::function<int()> count) : count_(std::move(count)) {
    if (count_)
      thread_ = std::thread([this] {
        while (!stop_) {
          max_ = std::max(max_.load(), count_());
          std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
      });
  }
  int stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    return max_;
  }
  ~ConnectionSampler() { stop(); }

 private:
  std::function<int()> count_;
  std::atomic<bool> stop_{false};
  std::atomic<int> max_{0};
  std::thread thread_;
};

void claim_complete(store::RecordStore& r, const std::string& backend, int jobs, int workers,
                    std::function<int()> count_connections = {}) {
  queue(r, jobs);
  std::atomic<int> done{0}, errors{0};
  ConnectionSampler sampler(count_connections);
  const auto t0 = Clock::now();
  std::vector<std::thread> pool;
  for (int w = 0; w < workers; ++w)
    pool.emplace_back([&, w] {
      for (;;) {
        try {
          auto job = r.claim(std::string("bench-").append(std::to_string(w)), 30, 3);
          if (!job) return;
          if (r.complete({job->id, job->lease}, {{"ok", true}})) ++done;
        } catch (const std::exception& e) {
          ++errors;
        }
      }
    });
  for (auto& t : pool) t.join();
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  const int max_connections = sampler.stop();
  nlohmann::json line = {{"name", "queue_claim_complete"},
                         {"backend", backend},
                         {"workers", workers},
                         {"jobs", jobs},
                         {"completed", done.load()},
                         {"errors", errors.load()},
                         {"seconds", s},
                         {"jobs_per_s", done / s}};
  // The server's own count of this database's backends (the sampler's included): what one
  // process with `workers` claiming threads costs a PostgreSQL's max_connections.
  if (count_connections) line["server_connections_max"] = max_connections;
  std::cout << line.dump() << std::endl;
}

void takeover(store::RecordStore& r, const std::string& backend, double lease_s) {
  queue(r, 1);
  auto job = r.claim("dies", lease_s, 3);
  const auto t0 = Clock::now();
  std::optional<store::Record> again;
  while (!(again = r.claim("survivor", 30, 3)))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  r.complete({again->id, again->lease}, {});
  std::cout << nlohmann::json{{"name", "lease_takeover"},    {"backend", backend},
                              {"lease_s", lease_s},          {"takeover_s", s},
                              {"attempts", again->attempts}, {"same_job", job->id == again->id}}
                   .dump()
            << std::endl;
}

}  // namespace

int main(int argc, char** argv) {
  const int jobs = argc > 1 ? std::atoi(argv[1]) : 2000;
  const int workers = 4;
  try {
    const fs::path dir = fs::temp_directory_path() / ("bench-queue-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    {
      store::SqliteRecordStore sqlite(dir / "fusiond.db", {});
      claim_complete(sqlite, "sqlite", jobs, workers);
      takeover(sqlite, "sqlite", 1.0);
    }
    fs::remove_all(dir);
    ::setenv("FUSION_PG_FSYNC", "on", 1);
    std::string why;
    test::PgCluster* pg = test::PgCluster::shared(&why);
    if (!pg) {
      std::cout << nlohmann::json{{"name", "queue_claim_complete"},
                                  {"backend", "postgresql"},
                                  {"skipped", why}}
                       .dump()
                << std::endl;
      return 0;
    }
    const std::string url = pg->fresh_database();
    store::PostgresRecordStore postgres(url, {});
    std::unique_ptr<PGconn, void (*)(PGconn*)> probe(PQconnectdb(url.c_str()), PQfinish);
    std::function<int()> count = [&]() -> int {
      PGresult* res = PQexec(probe.get(),
                             "SELECT count(*) FROM pg_stat_activity "
                             "WHERE datname = current_database()");
      int n = PQresultStatus(res) == PGRES_TUPLES_OK ? std::atoi(PQgetvalue(res, 0, 0)) : -1;
      PQclear(res);
      return n;
    };
    if (PQstatus(probe.get()) != CONNECTION_OK) count = {};
    claim_complete(postgres, "postgresql", jobs, workers, count);
    takeover(postgres, "postgresql", 1.0);
  } catch (const std::exception& e) {
    std::cerr << "bench_queue: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
