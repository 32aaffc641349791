#pragma once
// The connection layer under cpp-httplib's parser. Debian ships cpp-httplib compiled
// (libcpp-httplib.so), so its CPPHTTPLIB_* limits are fixed inside the library: defining them
// before including <httplib.h> would change nothing. Instead each connection is read through a
// GuardedStream that enforces, as the bytes arrive:
//   * a cap on the request line plus headers (bytes and lines: 431),
//   * a deadline for the request line and headers, and one for the whole request (408),
//   * an idle limit (no byte for read_timeout_s) and a minimum body rate over a sliding window
//     (408), which frame streams replace by their own policy (RateGuard::Policy),
// and a GuardedServer that runs every connection on its own thread (up to max_connections, so
// that slow clients cannot starve health probes or active uploads of threads) and answers 503
// to connections over the cap, and 429 to those over the cap per remote address.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <httplib.h>
#include <sys/socket.h>

#include "server/http/limits.hpp"

namespace fusion::http {

/// Why a connection stopped being read.
enum class ReadFailure { None, HeaderTooLarge, Timeout, Closed };

/// A socket read with the limits above: what cpp-httplib's parser reads from.
class GuardedStream : public httplib::Stream {
 public:
  GuardedStream(int sock, const ConnectionLimits& limits, const std::atomic<int>& listening);

  /// Waits up to `timeout_s` for the first byte of a request; false when none came (or the
  /// server is stopping).
  bool wait_request(double timeout_s);
  /// A request begins: the head limits and deadline apply until its blank line.
  void begin_request();
  /// The body of the current request is read under `policy` (frame streams call this).
  void set_body_policy(const RateGuard::Policy& policy);

  ReadFailure failure() const { return failure_; }
  const std::string& failure_message() const { return failure_message_; }
  /// The current request is answered without its body having been read: close afterwards.
  void close_after_response() { close_ = true; }
  bool must_close() const { return close_ || failure_ != ReadFailure::None; }
  bool body_left_unread() const { return close_; }
  bool in_head() const { return in_head_; }

  bool is_readable() const override;
  bool is_writable() const override;
  ssize_t read(char* ptr, std::size_t size) override;
  ssize_t write(const char* ptr, std::size_t size) override;
  void get_remote_ip_and_port(std::string& ip, int& port) const override;
  void get_local_ip_and_port(std::string& ip, int& port) const override;
  int socket() const override { return sock_; }

 private:
  bool fill();  // waits for and receives more bytes into buf_; false on failure or EOF
  void fail(ReadFailure why, std::string message);
  void count_head(const char* p, std::size_t n);  // head bytes and lines handed to the parser

  int sock_;
  ConnectionLimits limits_;
  const std::atomic<int>& listening_;  // the server's listening socket; -1 once stopping
  std::vector<char> buf_;
  std::size_t begin_ = 0, end_ = 0;
  RateGuard guard_;
  RateGuard::Clock::time_point request_start_{};
  bool in_head_ = true, close_ = false;
  std::size_t head_bytes_ = 0, line_bytes_ = 0;
  int head_lines_ = 0;
  char last_ = 0;
  ReadFailure failure_ = ReadFailure::None;
  std::string failure_message_;
};

/// The connection being served on this thread (null outside a request): for route handlers that
/// set a body policy or ask for the connection to be closed.
GuardedStream* current_connection();

/// Threads for connections: one per open connection, created as needed up to `max_threads`
/// (later connections wait for one), kept for reuse while `keep` or fewer are idle; more than
/// that end after `linger` idle, so that a burst's threads (and their stacks) go again.
class ConnectionThreads : public httplib::TaskQueue {
 public:
  explicit ConnectionThreads(std::size_t max_threads, std::size_t keep = 16,
                             std::chrono::milliseconds linger = std::chrono::seconds(30))
      : max_(max_threads), keep_(keep), linger_(linger) {}
  ~ConnectionThreads() override { shutdown(); }
  void enqueue(std::function<void()> fn) override;
  void shutdown() override;
  /// Threads alive now.
  std::size_t threads() const;

 private:
  void work();
  std::size_t max_, keep_;
  std::chrono::milliseconds linger_;
  mutable std::mutex mu_;
  std::condition_variable cv_, ended_;
  std::deque<std::function<void()>> jobs_;
  std::size_t live_ = 0, idle_ = 0;  // threads (detached: each counts itself out)
  bool stop_ = false;
};

/// Open connections per remote address, for the per-address cap. Thread-safe.
class AddressCounts {
 public:
  /// One more connection from `address`; its count now (this one included).
  int add(const std::string& address);
  /// One connection from `address` ended.
  void remove(const std::string& address);
  /// Connections open now from `address`.
  int count(const std::string& address) const;

 private:
  mutable std::mutex mu_;
  std::map<std::string, int> open_;  // only addresses with open connections
};

/// The address a connection counts against: an IPv4 peer's address, an IPv4-mapped IPv6 one
/// ("::ffff:10.0.0.1") as IPv4, and an IPv6 peer's /64 ("2001:db8:1:2::/64": one host usually
/// holds a whole /64, so counting single IPv6 addresses would cap nothing); empty for any
/// other family (not capped).
std::string address_key(const sockaddr_storage& peer);
/// address_key() of a connected socket's peer; empty when it has none.
std::string peer_address(int sock);

/// cpp-httplib's server with its connection loop replaced by one over GuardedStream.
class GuardedServer : public httplib::Server {
 public:
  /// `refused(status, code)` is told of every answer written outside cpp-httplib's parser (503
  /// too_many_connections over the connection cap, 429 too_many_connections_from_address over
  /// the per-address cap, 408/431 before a request line was read).
  GuardedServer(const ConnectionLimits& limits,
                std::function<void(int, const std::string&)> refused);
  /// After bind: a listen backlog for bursts of connections (cpp-httplib's is 5).
  void widen_backlog(int backlog);
  int open_connections() const { return open_.load(); }

 private:
  bool process_and_close_socket(int sock) override;
  void answer_raw(GuardedStream& strm, int status, const std::string& code,
                  const std::string& message, bool retry_after = false);

  ConnectionLimits limits_;
  std::function<void(int, const std::string&)> refused_;
  std::atomic<int> open_{0};
  AddressCounts per_address_;
};

}  // namespace fusion::http
