#pragma once
// A throwaway PostgreSQL cluster for the tests: initdb + pg_ctl in a temporary folder, served
// on a free loopback port (and a unix socket in the same folder), fsync off (on with
// FUSION_PG_FSYNC set, as the benchmarks do). As root it runs as
// the `postgres` user (Debian's package creates it; initdb refuses root), else as the caller.
// Absent binaries are a reason to skip (setup.sh installs postgresql, so CI has them).

#include <libpq-fe.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

namespace fusion::test {

class PgCluster {
 public:
  /// The cluster shared by the tests of this process, started on first use; nullptr with
  /// `why` set when PostgreSQL is not installed or will not start.
  static PgCluster* shared(std::string* why) {
    static std::string reason;
    static std::unique_ptr<PgCluster> cluster = [] {
      try {
        return std::unique_ptr<PgCluster>(new PgCluster());
      } catch (const std::exception& e) {
        reason = e.what();
        return std::unique_ptr<PgCluster>();
      }
    }();
    if (!cluster && why) *why = reason;
    return cluster.get();
  }

  ~PgCluster() {
    run("-m immediate stop >/dev/null 2>&1");
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  /// A URL of a fresh, empty database (created now).
  std::string fresh_database() {
    const std::string name = "t" + std::to_string(::getpid()) + "_" + std::to_string(++count_);
    PGconn* c = PQconnectdb(url("postgres").c_str());
    std::string error;
    if (PQstatus(c) != CONNECTION_OK) {
      error = PQerrorMessage(c);
    } else {
      PGresult* r = PQexec(c, ("CREATE DATABASE " + name).c_str());
      if (PQresultStatus(r) != PGRES_COMMAND_OK) error = PQresultErrorMessage(r);
      PQclear(r);
    }
    PQfinish(c);
    if (!error.empty()) throw std::runtime_error("CREATE DATABASE " + name + ": " + error);
    return url(name);
  }
  std::string url(const std::string& db) const {
    return "postgresql://fusiond@127.0.0.1:" + std::to_string(port_) + "/" + db;
  }
  int port() const { return port_; }

  /// Stops the server (fast: connections are cut) and starts it again on the same port.
  void restart() {
    if (run("-m fast -w stop >/dev/null 2>&1") != 0) throw std::runtime_error("pg_ctl stop failed");
    start();
  }
  void stop() { run("-m fast -w stop >/dev/null 2>&1"); }
  void start() {
    const std::string opts = "-k " + dir_.string() + " -p " + std::to_string(port_) +
                             " -c listen_addresses=127.0.0.1 -c max_connections=200 -c fsync=" +
                             (std::getenv("FUSION_PG_FSYNC") ? "on" : "off");
    if (run("-w -t 60 -l " + (dir_ / "log").string() + " -o '" + opts + "' start >/dev/null") != 0)
      throw std::runtime_error("pg_ctl start failed; see " + (dir_ / "log").string());
  }

 private:
  PgCluster() {
    bin_ = find_bin();
    if (bin_.empty())
      throw std::runtime_error(
          "PostgreSQL's initdb is not installed (apt-get install postgresql, as setup.sh does)");
    dir_ = std::filesystem::temp_directory_path() /
           ("fusiond-pg-" + std::to_string(::getpid()) + "-" + std::to_string(std::rand()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    if (::getuid() == 0) {
      const passwd* pw = ::getpwnam("postgres");
      if (!pw) pw = ::getpwnam("nobody");
      if (!pw) throw std::runtime_error("running as root and no postgres or nobody user for initdb");
      user_ = pw->pw_name;
      if (::chown(dir_.c_str(), pw->pw_uid, pw->pw_gid) != 0)
        throw std::runtime_error("cannot chown " + dir_.string() + " to " + user_);
    }
    port_ = free_port();
    const std::string initdb = as_user() + (bin_ / "initdb").string() + " -D " +
                               (dir_ / "data").string() +
                               " -A trust -U fusiond -E UTF8 --no-sync >" + (dir_ / "initdb.log").string() +
                               " 2>&1";
    if (std::system(initdb.c_str()) != 0)
      throw std::runtime_error("initdb failed; see " + (dir_ / "initdb.log").string());
    start();
  }

  std::string as_user() const { return user_.empty() ? "" : "runuser -u " + user_ + " -- "; }
  int run(const std::string& args) const {
    const std::string cmd =
        as_user() + (bin_ / "pg_ctl").string() + " -D " + (dir_ / "data").string() + " " + args;
    return std::system(cmd.c_str());
  }

  static std::filesystem::path find_bin() {
    if (const char* env = std::getenv("FUSION_PG_BIN")) return env;
    std::filesystem::path best;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator("/usr/lib/postgresql", ec))
      if (std::filesystem::exists(e.path() / "bin" / "initdb")) best = e.path() / "bin";
    return best;
  }

  static int free_port() {
    int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof a;
    if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0)
      throw std::runtime_error("no free loopback port");
    const int port = ntohs(a.sin_port);
    ::close(fd);
    return port;
  }

  std::filesystem::path bin_, dir_;
  std::string user_;
  int port_ = 0;
  int count_ = 0;
};

}  // namespace fusion::test
