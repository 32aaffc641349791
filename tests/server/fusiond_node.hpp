#pragma once
// One fusiond process for the multi-process tests (tests/server/multinode_test.cpp,
// s3_node_test.cpp): started on a free port with its data under a directory, its stderr in a
// log, killed with any signal, /metrics read by name.

#include <httplib.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace fusion::test {

// One fusiond process; its stderr goes to `log`.
class Node {
 public:
  Node(const std::filesystem::path& dir, std::vector<std::string> args) : dir_(dir), args_(std::move(args)) {}
  ~Node() {
    if (pid_ > 0) kill(SIGKILL);
  }
  void start() {
    std::filesystem::create_directories(dir_);
    const std::filesystem::path port_file = dir_ / "port";
    std::filesystem::remove(port_file);
    std::vector<std::string> argv = {FUSIOND_BINARY, "--listen", "127.0.0.1:0", "--data",
                                     (dir_ / "data").string(), "--port-file", port_file.string(),
                                     "--web", "none"};
    argv.insert(argv.end(), args_.begin(), args_.end());
    pid_ = ::fork();
    if (pid_ == 0) {
      const int fd = ::open(log().c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) ::dup2(fd, 2);
      std::vector<char*> c;
      for (auto& a : argv) c.push_back(a.data());
      c.push_back(nullptr);
      ::execv(FUSIOND_BINARY, c.data());
      ::_exit(127);
    }
    const auto t0 = std::chrono::steady_clock::now();
    while (!std::filesystem::exists(port_file) && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(30))
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(std::filesystem::exists(port_file)) << "fusiond did not start: " << read_log();
    std::ifstream(port_file) >> port_;
  }
  void kill(int sig) {
    ::kill(pid_, sig);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  std::filesystem::path log() const { return dir_ / "log"; }
  std::string read_log() const {
    std::ifstream in(log());
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  // A gauge or counter's value from /metrics (-1 when absent).
  double metric(const std::string& name) const {
    httplib::Client c("127.0.0.1", port_);
    auto r = c.Get("/metrics");
    if (!r) return -1;
    std::istringstream in(r->body);
    for (std::string line; std::getline(in, line);)
      if (line.rfind(name + " ", 0) == 0) return std::stod(line.substr(name.size() + 1));
    return -1;
  }

 private:
  std::filesystem::path dir_;
  std::vector<std::string> args_;
  pid_t pid_ = -1;
  int port_ = 0;
};

inline std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}


}  // namespace fusion::test
