#pragma once
// Limits on connections and requests (connection.hpp enforces them as bytes arrive), and the
// RateGuard that checks a request's deadline, idle time and minimum rate. No cpp-httplib here, so
// that ServerOptions can hold them without pulling the library into every includer.

#include <chrono>
#include <cstddef>
#include <string>

namespace fusion::http {

/// A request's progress against a deadline, an idle limit and a minimum rate. Socket-free: the
/// caller passes the times.
class RateGuard {
 public:
  using Clock = std::chrono::steady_clock;
  struct Policy {
    double deadline_s = 0;       // from start(); 0: none
    double idle_s = 30;          // the longest wait for a byte
    double min_bytes_per_s = 0;  // 0: no minimum rate
    double window_s = 10;        // the rate is checked over each window of this length
  };
  enum class Verdict { Ok, Deadline, Idle, TooSlow };

  void start(const Policy& policy, Clock::time_point now);
  /// `n` bytes arrived at `now`.
  void add(std::size_t n, Clock::time_point now);
  /// Whether the request may go on at `now`; closes a window once it is over.
  Verdict check(Clock::time_point now);
  /// Seconds a read may wait from `now` before check() has to run again (at least 1 ms).
  double wait_s(Clock::time_point now) const;
  /// What a verdict means for this policy, for an error message.
  std::string describe(Verdict v) const;
  const Policy& policy() const { return policy_; }

 private:
  Policy policy_;
  Clock::time_point start_{}, last_byte_{}, window_start_{};
  std::size_t window_bytes_ = 0;
};

struct ConnectionLimits {
  int max_connections = 512;                 // open at once; more are answered 503 and closed
  /// Open at once from one remote address (loopback too); more are answered 429 and closed, so
  /// that one client holding sockets cannot take the others' share. 0: no per-address cap.
  int max_connections_per_address = 64;
  std::size_t max_header_bytes = 64u << 10;  // request line + headers
  int max_header_lines = 100;                // header lines (the request line not counted)
  double header_timeout_s = 10;              // for the request line and headers
  double request_timeout_s = 600;            // for a whole request but a frame stream
  double read_timeout_s = 30;                // the longest wait for the next byte of a request
  double write_timeout_s = 30;
  double keep_alive_timeout_s = 5;  // the longest wait for a connection's next request
  int keep_alive_max_requests = 1000;
  double min_body_bytes_per_s = 4096;  // over each window of rate_window_s; 0: none
  double rate_window_s = 10;
};

}  // namespace fusion::http
