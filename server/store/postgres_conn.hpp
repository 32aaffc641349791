#pragma once
// PostgresRecordStore's libpq plumbing (not a public header): one connection, its results,
// parameters as text, and the transaction guard.

#include <libpq-fe.h>

#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>
#include <vector>

#include "server/store/postgres_records.hpp"

namespace fusion::store {

/// The server went away mid-operation (restart, failover, network): worth one retry on a
/// fresh connection.
struct ConnectionLost : std::runtime_error {
  using std::runtime_error::runtime_error;
};

using Param = std::optional<std::string>;  // nullopt: SQL NULL

inline Param num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return std::string(buf);
}
inline Param num(std::int64_t v) { return std::to_string(v); }
inline Param num(int v) { return std::to_string(v); }

// A query's result, cleared on destruction.
class PgResult {
 public:
  explicit PgResult(PGresult* r) : r_(r) {}
  ~PgResult() { PQclear(r_); }
  PgResult(PgResult&& o) noexcept : r_(o.r_) { o.r_ = nullptr; }
  PgResult(const PgResult&) = delete;
  int rows() const { return PQntuples(r_); }
  bool is_null(int row, int col) const { return PQgetisnull(r_, row, col); }
  std::string text(int row, int col) const { return PQgetvalue(r_, row, col); }
  double real(int row, int col) const { return std::strtod(PQgetvalue(r_, row, col), nullptr); }
  std::int64_t integer(int row, int col) const {
    return std::strtoll(PQgetvalue(r_, row, col), nullptr, 10);
  }
  // Rows an UPDATE/DELETE touched.
  int affected() const { return std::atoi(PQcmdTuples(r_)); }
  PGresult* get() const { return r_; }

 private:
  PGresult* r_;
};

class PostgresRecordStore::Connection {
 public:
  Connection(const std::string& url, int connect_timeout_s) {
    const std::string timeout = std::to_string(connect_timeout_s);
    // The URL first (expanded as a connection string), then what fusiond sets on top of it.
    const char* keys[] = {"dbname", "connect_timeout", "application_name", nullptr};
    const char* values[] = {url.c_str(), timeout.c_str(), "fusiond", nullptr};
    c_ = PQconnectdbParams(keys, values, 1);
    if (!c_ || PQstatus(c_) != CONNECTION_OK) {
      std::string why = c_ ? PQerrorMessage(c_) : "out of memory";
      while (!why.empty() && (why.back() == '\n' || why.back() == ' ')) why.pop_back();
      PQfinish(c_);
      c_ = nullptr;
      throw Unavailable("postgresql: cannot connect (" + why + ")");
    }
    exec("SET client_min_messages = warning");
  }
  ~Connection() { PQfinish(c_); }
  Connection(const Connection&) = delete;

  bool ok() const { return PQstatus(c_) == CONNECTION_OK; }
  PGconn* raw() { return c_; }

  // Several statements at once, no parameters (the schema).
  void script(const char* sql) {
    PgResult r(PQexec(c_, sql));
    check(r, sql);
  }

  PgResult exec(const char* sql, const std::vector<Param>& params = {}) {
    std::vector<const char*> values;
    for (const Param& p : params) values.push_back(p ? p->c_str() : nullptr);
    PgResult r(PQexecParams(c_, sql, static_cast<int>(values.size()), nullptr, values.data(),
                            nullptr, nullptr, 0));
    check(r, sql);
    return r;
  }

 private:
  void check(const PgResult& r, const char* sql) {
    const ExecStatusType st = r.get() ? PQresultStatus(r.get()) : PGRES_FATAL_ERROR;
    if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) return;
    std::string why = r.get() ? PQresultErrorMessage(r.get()) : PQerrorMessage(c_);
    while (!why.empty() && (why.back() == '\n' || why.back() == ' ')) why.pop_back();
    const char* state = r.get() ? PQresultErrorField(r.get(), PG_DIAG_SQLSTATE) : nullptr;
    const std::string code = state ? state : "";
    // Class 08: connection exceptions; 57P01-03: the server is shutting down or restarting.
    if (PQstatus(c_) != CONNECTION_OK || code.rfind("08", 0) == 0 || code.rfind("57P", 0) == 0)
      throw ConnectionLost("postgresql: the connection was lost (" + why + ")");
    throw std::runtime_error("postgresql: " + why + " in " + std::string(sql).substr(0, 80));
  }

  PGconn* c_ = nullptr;
};

}  // namespace fusion::store
