#pragma once
// s3rver (npm, tests/s3; setup.sh installs it) as the tests' S3-protocol server: started with
// node on a free loopback port over a temporary directory, with one bucket, and stopped and
// started again on the same port and directory to fake an outage. S3Server::shared() is null
// (with the reason) where node or s3rver are missing, so that the tests skip.

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "server/store/s3_client.hpp"

namespace fusion::test {

class S3Server {
 public:
  static constexpr const char* kBucket = "fusiond";

  /// The process's server, started on first use; null, with `why`, when it cannot run here.
  static S3Server* shared(std::string* why) {
    static std::string reason;
    static std::unique_ptr<S3Server> server = [] {
      auto s = std::unique_ptr<S3Server>(new S3Server());
      reason = s->start();
      return reason.empty() ? std::move(s) : nullptr;
    }();
    if (!server && why) *why = reason;
    return server.get();
  }

  ~S3Server() {
    stop();
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  std::string endpoint() const { return "http://127.0.0.1:" + std::to_string(port_); }
  /// A config for the bucket under `prefix` ("t1234/"), with s3rver's fixed credentials.
  store::s3::Config config(const std::string& prefix) const {
    store::s3::Config c;
    c.endpoint = endpoint();
    c.region = "us-east-1";
    c.bucket = kBucket;
    c.prefix = prefix;
    c.credentials = {"S3RVER", "S3RVER", ""};
    return c;
  }

  /// Starts the server (again); "" once it answers, else why not.
  std::string start() {
    const char* script = FUSION_S3RVER;
    if (!std::filesystem::exists(script))
      return std::string(script) + " is missing (setup.sh runs npm ci --prefix tests/s3)";
    if (std::system("node --version >/dev/null 2>&1") != 0) return "node is not installed";
    if (port_ == 0) port_ = free_port();
    std::filesystem::create_directories(dir_);
    const std::string port = std::to_string(port_), dir = dir_.string();
    pid_ = ::fork();
    if (pid_ == 0) {
      const int null = ::open("/dev/null", O_WRONLY);
      if (null >= 0) ::dup2(null, 1);
      // s3rver's ListObjectsV2 continuation tokens are DES-encrypted: OpenSSL 3 (Node 17+) has
      // DES only in its legacy provider.
      std::vector<std::string> args = {"node", "--openssl-legacy-provider", script, "-d", dir,
                                       "-a", "127.0.0.1", "-p", port, "-s",
                                       "--configure-bucket", kBucket};
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execvp("node", argv.data());
      ::_exit(127);
    }
    store::s3::Config c = config("");
    c.retry_s = 0;
    c.timeout_s = 2;
    store::s3::Client client(c);
    for (auto t0 = std::chrono::steady_clock::now();
         std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20);) {
      store::s3::Request head;
      head.method = "HEAD";
      try {
        if (client.send(head, "bucket").status == 200) return "";
      } catch (const std::exception&) {
      }
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return "s3rver exited at start (status " + std::to_string(status) + ")";
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    stop();
    return "s3rver did not answer within 20 s";
  }

  /// Kills the server (its objects stay in the directory for the next start()).
  void stop() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }

 private:
  S3Server()
      : dir_(std::filesystem::temp_directory_path() /
             ("fusiond-s3rver-" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(dir_);
  }

  static int free_port() {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof a;
    int port = 0;
    if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0)
      port = ntohs(a.sin_port);
    ::close(fd);
    return port;
  }

  std::filesystem::path dir_;
  int port_ = 0;
  pid_t pid_ = -1;
};

}  // namespace fusion::test
