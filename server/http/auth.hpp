#pragma once
// Bearer tokens for fusiond (--token-file) and the rules that use them:
//   * /healthz and /readyz, CORS preflights (OPTIONS) and paths outside /v1 and /metrics (the
//     dashboard's static files, which hold no data) are open;
//   * GET and HEAD need a read or a write token; every other method (create, upload, stream,
//     finish, cancel, delete) needs a write token;
//   * no or a malformed Authorization header, or an unknown token: 401 with
//     WWW-Authenticate: Bearer; a read-only token on a write: 403.
// Without a token file every request is allowed (fusiond then listens on loopback by default).

#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "server/http/api.hpp"

namespace fusion::http {

enum class Access { Read, Write };

/// The tokens of a token file: one "write TOKEN" or "read TOKEN" per line; blank lines and
/// lines starting with '#' are skipped. Tokens are 16 to 256 printable non-blank ASCII
/// characters.
class Tokens {
 public:
  /// Throws std::invalid_argument naming the file and line when it cannot be read or parsed,
  /// or holds no token.
  static Tokens load(const std::filesystem::path& path);
  /// Parses the text of a token file (`name` is used in messages).
  static Tokens parse(const std::string& text, const std::string& name);

  /// The access a token grants, nullopt when it is unknown.
  std::optional<Access> find(const std::string& token) const;
  std::size_t size() const { return tokens_.size(); }

 private:
  std::map<std::string, Access> tokens_;
};

/// nullopt when `tokens` is null (no token file) or the request may go on; otherwise the
/// 401/403 JSON error to answer with.
std::optional<Response> authorize(const Tokens* tokens, const std::string& method,
                                  const std::string& path, const std::string& authorization);

/// Whether `host` (of --listen) is a loopback address: localhost, 127.0.0.0/8 or ::1.
bool is_loopback(const std::string& host);

}  // namespace fusion::http
