#include "server/http/connection.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>

#include "server/http/api.hpp"

namespace fusion::http {
namespace {

using Clock = RateGuard::Clock;

double seconds(Clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

thread_local GuardedStream* tls_connection = nullptr;

// Waits up to `timeout_s` for `events` on `sock`: >0 ready, 0 timed out, <0 error.
int wait_for(int sock, short events, double timeout_s) {
  pollfd p{sock, events, 0};
  const int ms = std::max(0, static_cast<int>(std::ceil(timeout_s * 1000)));
  for (;;) {
    const int r = ::poll(&p, 1, ms);
    if (r < 0 && errno == EINTR) continue;
    return r;
  }
}

std::string fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

const char* reason(int status) {
  switch (status) {
    case 408:
      return "Request Timeout";
    case 429:
      return "Too Many Requests";
    case 431:
      return "Request Header Fields Too Large";
    case 503:
      return "Service Unavailable";
    default:
      return "Error";
  }
}

}  // namespace

void RateGuard::start(const Policy& policy, Clock::time_point now) {
  policy_ = policy;
  start_ = last_byte_ = window_start_ = now;
  window_bytes_ = 0;
}

void RateGuard::add(std::size_t n, Clock::time_point now) {
  if (n == 0) return;
  last_byte_ = now;
  window_bytes_ += n;
}

RateGuard::Verdict RateGuard::check(Clock::time_point now) {
  if (policy_.deadline_s > 0 && seconds(now - start_) >= policy_.deadline_s)
    return Verdict::Deadline;
  if (policy_.idle_s > 0 && seconds(now - last_byte_) >= policy_.idle_s) return Verdict::Idle;
  if (policy_.min_bytes_per_s > 0 && seconds(now - window_start_) >= policy_.window_s) {
    if (static_cast<double>(window_bytes_) < policy_.min_bytes_per_s * policy_.window_s)
      return Verdict::TooSlow;
    window_start_ = now;
    window_bytes_ = 0;
  }
  return Verdict::Ok;
}

double RateGuard::wait_s(Clock::time_point now) const {
  double w = 3600;
  if (policy_.deadline_s > 0) w = std::min(w, policy_.deadline_s - seconds(now - start_));
  if (policy_.idle_s > 0) w = std::min(w, policy_.idle_s - seconds(now - last_byte_));
  if (policy_.min_bytes_per_s > 0) w = std::min(w, policy_.window_s - seconds(now - window_start_));
  return std::max(w, 0.001);
}

std::string RateGuard::describe(Verdict v) const {
  switch (v) {
    case Verdict::Deadline:
      return "the request took longer than " + fmt(policy_.deadline_s) + " s";
    case Verdict::Idle:
      return "no data for " + fmt(policy_.idle_s) + " s";
    case Verdict::TooSlow:
      return "fewer than " + fmt(policy_.min_bytes_per_s) + " bytes/s over " +
             fmt(policy_.window_s) + " s";
    case Verdict::Ok:
      break;
  }
  return "";
}

GuardedStream::GuardedStream(int sock, const ConnectionLimits& limits,
                             const std::atomic<int>& listening)
    : sock_(sock), limits_(limits), listening_(listening), buf_(16u << 10) {}

bool GuardedStream::wait_request(double timeout_s) {
  if (begin_ < end_) return true;  // a pipelined request is buffered already
  begin_ = end_ = 0;
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(timeout_s));
  for (;;) {
    if (listening_.load() < 0) return false;
    const double left = seconds(until - Clock::now());
    if (left <= 0) return false;
    const int r = wait_for(sock_, POLLIN, std::min(left, 0.1));
    if (r < 0) return false;
    if (r == 0) continue;
    const ssize_t n = ::recv(sock_, buf_.data(), buf_.size(), 0);
    if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
    if (n <= 0) return false;
    end_ = static_cast<std::size_t>(n);
    return true;
  }
}

void GuardedStream::begin_request() {
  request_start_ = Clock::now();
  RateGuard::Policy head;
  head.deadline_s = limits_.header_timeout_s;
  head.idle_s = limits_.read_timeout_s;
  guard_.start(head, request_start_);
  in_head_ = true;
  head_bytes_ = line_bytes_ = 0;
  head_lines_ = 0;
  last_ = 0;
}

void GuardedStream::set_body_policy(const RateGuard::Policy& policy) {
  guard_.start(policy, Clock::now());
}

void GuardedStream::fail(ReadFailure why, std::string message) {
  if (failure_ != ReadFailure::None) return;
  failure_ = why;
  failure_message_ = std::move(message);
}

void GuardedStream::count_head(const char* p, std::size_t n) {
  for (std::size_t i = 0; i < n && in_head_; ++i) {
    const char c = p[i];
    if (++head_bytes_ > limits_.max_header_bytes) {
      fail(ReadFailure::HeaderTooLarge, "the request line and headers exceed " +
                                            std::to_string(limits_.max_header_bytes) + " bytes");
      return;
    }
    if (c == '\n') {
      if (line_bytes_ == 1 && last_ == '\r' && head_lines_ >= 1) {
        // The blank line: the body (if any) follows, under the body policy.
        in_head_ = false;
        RateGuard::Policy body;
        body.deadline_s =
            std::max(0.001, limits_.request_timeout_s - seconds(Clock::now() - request_start_));
        body.idle_s = limits_.read_timeout_s;
        body.min_bytes_per_s = limits_.min_body_bytes_per_s;
        body.window_s = limits_.rate_window_s;
        guard_.start(body, Clock::now());
        return;
      }
      if (++head_lines_ - 1 > limits_.max_header_lines) {
        fail(ReadFailure::HeaderTooLarge,
             "more than " + std::to_string(limits_.max_header_lines) + " header lines");
        return;
      }
      line_bytes_ = 0;
    } else {
      ++line_bytes_;
    }
    last_ = c;
  }
}

bool GuardedStream::fill() {
  begin_ = end_ = 0;
  for (;;) {
    const auto now = Clock::now();
    if (in_head_ && listening_.load() < 0) {
      fail(ReadFailure::Closed, "the server is stopping");
      return false;
    }
    if (const auto v = guard_.check(now); v != RateGuard::Verdict::Ok) {
      fail(ReadFailure::Timeout, guard_.describe(v));
      return false;
    }
    const int r = wait_for(sock_, POLLIN, std::min(guard_.wait_s(now), 0.25));
    if (r < 0) {
      fail(ReadFailure::Closed, "the connection failed");
      return false;
    }
    if (r == 0) continue;
    const ssize_t n = ::recv(sock_, buf_.data(), buf_.size(), 0);
    if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
    if (n <= 0) return false;  // end of stream (or a reset): the parser sees 0 / -1
    end_ = static_cast<std::size_t>(n);
    guard_.add(end_, Clock::now());
    return true;
  }
}

ssize_t GuardedStream::read(char* ptr, std::size_t size) {
  if (failure_ != ReadFailure::None) return -1;
  if (begin_ == end_ && !fill()) return failure_ == ReadFailure::None ? 0 : -1;
  const std::size_t n = std::min(size, end_ - begin_);
  if (in_head_) {
    count_head(buf_.data() + begin_, n);
    if (failure_ != ReadFailure::None) return -1;
  }
  std::copy_n(buf_.data() + begin_, n, ptr);
  begin_ += n;
  return static_cast<ssize_t>(n);
}

bool GuardedStream::is_readable() const {
  return begin_ < end_ || wait_for(sock_, POLLIN, limits_.read_timeout_s) > 0;
}

bool GuardedStream::is_writable() const {
  return wait_for(sock_, POLLOUT, limits_.write_timeout_s) > 0;
}

ssize_t GuardedStream::write(const char* ptr, std::size_t size) {
  if (!is_writable()) return -1;
  for (;;) {
    const ssize_t n = ::send(sock_, ptr, size, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    return n;
  }
}

namespace {

void address(int sock, bool peer, std::string& ip, int& port) {
  sockaddr_storage a{};
  socklen_t len = sizeof a;
  auto* sa = reinterpret_cast<sockaddr*>(&a);
  if ((peer ? ::getpeername(sock, sa, &len) : ::getsockname(sock, sa, &len)) != 0) return;
  char host[NI_MAXHOST], service[NI_MAXSERV];
  if (::getnameinfo(sa, len, host, sizeof host, service, sizeof service,
                    NI_NUMERICHOST | NI_NUMERICSERV) != 0)
    return;
  ip = host;
  port = std::atoi(service);
}

}  // namespace

void GuardedStream::get_remote_ip_and_port(std::string& ip, int& port) const {
  address(sock_, true, ip, port);
}

void GuardedStream::get_local_ip_and_port(std::string& ip, int& port) const {
  address(sock_, false, ip, port);
}

GuardedStream* current_connection() {
  return tls_connection;
}

void ConnectionThreads::enqueue(std::function<void()> fn) {
  std::lock_guard<std::mutex> lock(mu_);
  jobs_.push_back(std::move(fn));
  if (jobs_.size() > idle_ && live_ < max_) {
    ++live_;
    std::thread([this] { work(); }).detach();
  } else {
    cv_.notify_one();
  }
}

void ConnectionThreads::work() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    ++idle_;
    const bool woken = cv_.wait_for(lock, linger_, [this] { return stop_ || !jobs_.empty(); });
    --idle_;
    if (jobs_.empty() && (stop_ || (!woken && idle_ >= keep_))) break;
    if (jobs_.empty()) continue;
    std::function<void()> fn = std::move(jobs_.front());
    jobs_.pop_front();
    lock.unlock();
    fn();
    lock.lock();
  }
  --live_;
  ended_.notify_all();  // under the lock: shutdown() cannot return before this thread lets go
}

void ConnectionThreads::shutdown() {
  std::unique_lock<std::mutex> lock(mu_);
  stop_ = true;
  cv_.notify_all();
  ended_.wait(lock, [this] { return live_ == 0; });
}

std::size_t ConnectionThreads::threads() const {
  std::lock_guard<std::mutex> lock(mu_);
  return live_;
}

int AddressCounts::add(const std::string& address) {
  std::lock_guard<std::mutex> lock(mu_);
  return ++open_[address];
}

void AddressCounts::remove(const std::string& address) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = open_.find(address);
  if (it != open_.end() && --it->second <= 0) open_.erase(it);
}

int AddressCounts::count(const std::string& address) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = open_.find(address);
  return it == open_.end() ? 0 : it->second;
}

std::string address_key(const sockaddr_storage& a) {
  char text[INET6_ADDRSTRLEN] = {};
  if (a.ss_family == AF_INET) {
    const auto* in = reinterpret_cast<const sockaddr_in*>(&a);
    if (!::inet_ntop(AF_INET, &in->sin_addr, text, sizeof text)) return "";
    return text;
  }
  if (a.ss_family != AF_INET6) return "";
  const auto* in6 = reinterpret_cast<const sockaddr_in6*>(&a);
  if (IN6_IS_ADDR_V4MAPPED(&in6->sin6_addr)) {
    // A dual-stack listener sees IPv4 clients as ::ffff:a.b.c.d: count them as a.b.c.d.
    if (!::inet_ntop(AF_INET, &in6->sin6_addr.s6_addr[12], text, sizeof text)) return "";
    return text;
  }
  in6_addr prefix = in6->sin6_addr;
  for (int i = 8; i < 16; ++i) prefix.s6_addr[i] = 0;
  if (!::inet_ntop(AF_INET6, &prefix, text, sizeof text)) return "";
  return std::string(text) + "/64";
}

std::string peer_address(int sock) {
  sockaddr_storage a{};
  socklen_t len = sizeof a;
  if (::getpeername(sock, reinterpret_cast<sockaddr*>(&a), &len) != 0) return "";
  return address_key(a);
}

GuardedServer::GuardedServer(const ConnectionLimits& limits,
                             std::function<void(int, const std::string&)> refused)
    : limits_(limits), refused_(std::move(refused)) {
  // One thread per open connection, plus some to answer 503 to those over the cap.
  const std::size_t threads = static_cast<std::size_t>(limits_.max_connections) + 32;
  new_task_queue = [threads] { return new ConnectionThreads(threads); };
}

void GuardedServer::widen_backlog(int backlog) {
  // Linux takes a second listen() on a listening socket as a new backlog.
  if (svr_sock_ >= 0) ::listen(svr_sock_, backlog);
}

void GuardedServer::answer_raw(GuardedStream& strm, int status, const std::string& code,
                               const std::string& message, bool retry_after) {
  if (refused_) refused_(status, code);  // counted before the client can see it
  const Response e = error_response(status, code, message);
  std::string out =
      "HTTP/1.1 " + std::to_string(status) + " " + reason(status) +
      "\r\nContent-Type: application/json\r\nContent-Length: " + std::to_string(e.body.size()) +
      (retry_after ? "\r\nRetry-After: 1" : "") + "\r\nConnection: close\r\n\r\n" + e.body;
  std::size_t sent = 0;
  while (sent < out.size()) {
    const ssize_t n = strm.write(out.data() + sent, out.size() - sent);
    if (n <= 0) break;
    sent += static_cast<std::size_t>(n);
  }
}

bool GuardedServer::process_and_close_socket(int sock) {
  const int cap = limits_.max_connections_per_address;
  const std::string peer = cap > 0 ? peer_address(sock) : std::string();
  const int from_peer = peer.empty() ? 0 : per_address_.add(peer);
  // Connections refused for their address do not count against max_connections: a client
  // flooding from one address must not push the others over the total cap.
  const bool over_address = cap > 0 && from_peer > cap;
  const int open = over_address ? 0 : ++open_;
  GuardedStream strm(sock, limits_, svr_sock_);
  // How long to read and drop what the client still sends after our answer (see below). A
  // refused connection gets a short grace only: a refusal must hold its thread briefly.
  constexpr double kRefusalLinger = 0.25;
  double linger_s = 0;
  if (over_address) {
    answer_raw(strm, 429, "too_many_connections_from_address",
               "this server holds at most " + std::to_string(cap) +
                   " connections from one address (" + peer + "); close one or retry later",
               true);
    linger_s = kRefusalLinger;
  } else if (open > limits_.max_connections) {
    answer_raw(strm, 503, "too_many_connections",
               "this server holds at most " + std::to_string(limits_.max_connections) +
                   " connections; retry later",
               true);
    linger_s = kRefusalLinger;
  } else {
    tls_connection = &strm;
    double wait = limits_.header_timeout_s;
    for (int i = 0; i < limits_.keep_alive_max_requests; ++i) {
      if (!strm.wait_request(wait)) break;
      strm.begin_request();
      bool closed = false;
      const bool last = i + 1 == limits_.keep_alive_max_requests;
      const bool ok = process_request(strm, last, closed, nullptr);
      // Failed before a request line was read: cpp-httplib answers nothing, we do.
      if (!ok && strm.in_head() && strm.failure() == ReadFailure::HeaderTooLarge)
        answer_raw(strm, 431, "headers_too_large", strm.failure_message());
      else if (!ok && strm.in_head() && strm.failure() == ReadFailure::Timeout)
        answer_raw(strm, 408, "request_timeout", strm.failure_message());
      if (!ok || closed || strm.must_close()) {
        if (strm.body_left_unread() || strm.failure() == ReadFailure::HeaderTooLarge) linger_s = 5;
        break;
      }
      wait = limits_.keep_alive_timeout_s;
    }
    tls_connection = nullptr;
  }
  if (linger_s > 0) {
    // Unread request bytes make close() send a reset, which can destroy the answer before the
    // client reads it (many clients send the whole body first): end our side, then read and
    // drop what the client still sends, up to 64 MiB or linger_s, never holding it in memory.
    ::shutdown(sock, SHUT_WR);
    char drop[16384];
    std::size_t dropped = 0;
    const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                          std::chrono::duration<double>(linger_s));
    while (dropped < (64u << 20) && Clock::now() < until &&
           wait_for(sock, POLLIN, seconds(until - Clock::now())) > 0) {
      const ssize_t n = ::recv(sock, drop, sizeof drop, 0);
      if (n <= 0) break;
      dropped += static_cast<std::size_t>(n);
    }
  }
  ::shutdown(sock, SHUT_RDWR);
  ::close(sock);
  if (!peer.empty()) per_address_.remove(peer);
  if (!over_address) --open_;
  return true;
}

}  // namespace fusion::http
