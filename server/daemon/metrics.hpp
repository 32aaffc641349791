#pragma once
// Counters the daemon keeps in memory for GET /metrics (the store supplies jobs by state and
// bytes stored at scrape time). Thread-safe; cheap enough to bump on every request.

#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>

namespace fusion::daemon {

class Metrics {
 public:
  /// One answered HTTP request.
  void request(const std::string& method, int status) {
    std::lock_guard lock(mutex_);
    ++requests_[{method, status}];
  }
  /// A connection refused before a request was read: `reason` "total" (over --max-connections)
  /// or "per_address" (over --max-connections-per-address).
  void connection_refused(const std::string& reason) {
    std::lock_guard lock(mutex_);
    ++refused_[reason];
  }
  /// One acknowledged frame of `bytes` (depth + colour as uploaded).
  void frame(std::uint64_t bytes) {
    frames_ += 1;
    frame_bytes_ += bytes;
  }
  /// A job stage took `seconds`.
  void stage(const std::string& name, double seconds) {
    std::lock_guard lock(mutex_);
    auto& s = stages_[name];
    s.count += 1;
    s.sum += seconds;
  }
  /// A job ended in `state` (done, failed, cancelled).
  void job_finished(const std::string& state) {
    std::lock_guard lock(mutex_);
    ++jobs_finished_[state];
  }

  /// The counters in Prometheus text exposition format (without the store's gauges).
  std::string prometheus() const;

 private:
  struct Stage {
    std::uint64_t count = 0;
    double sum = 0;
  };
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, int>, std::uint64_t> requests_;
  std::map<std::string, Stage> stages_;
  std::map<std::string, std::uint64_t> jobs_finished_;
  std::map<std::string, std::uint64_t> refused_;
  std::atomic<std::uint64_t> frames_{0}, frame_bytes_{0};
};

/// A Prometheus label value with \, " and newlines escaped.
std::string prometheus_label(const std::string& value);

}  // namespace fusion::daemon
