#include "server/http/auth.hpp"

#include <fstream>
#include <sstream>
#include <stdexcept>

namespace fusion::http {

Tokens Tokens::load(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path.string() + ": cannot read the token file");
  std::ostringstream text;
  text << in.rdbuf();
  return parse(text.str(), path.string());
}

Tokens Tokens::parse(const std::string& text, const std::string& name) {
  Tokens t;
  std::istringstream in(text);
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream words(line);
    std::string kind, token, extra;
    if (!(words >> kind) || kind[0] == '#') continue;
    const std::string where = name + ":" + std::to_string(n) + ": ";
    if (kind != "read" && kind != "write")
      throw std::invalid_argument(where + "expected 'read TOKEN' or 'write TOKEN', not '" + kind +
                                  "'");
    if (!(words >> token)) throw std::invalid_argument(where + "the token is missing");
    if (words >> extra) throw std::invalid_argument(where + "more than one token on the line");
    if (token.size() < 16 || token.size() > 256)
      throw std::invalid_argument(where + "a token has 16 to 256 characters");
    for (char c : token)
      if (c < 0x21 || c > 0x7e)
        throw std::invalid_argument(where + "a token is printable ASCII without blanks");
    if (t.tokens_.count(token)) throw std::invalid_argument(where + "the token is listed twice");
    t.tokens_[token] = kind == "write" ? Access::Write : Access::Read;
  }
  if (t.tokens_.empty()) throw std::invalid_argument(name + ": no tokens in the token file");
  return t;
}

std::optional<Access> Tokens::find(const std::string& token) const {
  auto it = tokens_.find(token);
  if (it == tokens_.end()) return std::nullopt;
  return it->second;
}

std::optional<Response> authorize(const Tokens* tokens, const std::string& method,
                                  const std::string& path, const std::string& authorization) {
  if (!tokens) return std::nullopt;
  if (method == "OPTIONS") return std::nullopt;
  // By the first segment, as the router sees it ("//v1/scans" is routed as /v1/scans).
  const auto begin = path.find_first_not_of('/');
  const std::string first =
      begin == std::string::npos ? "" : path.substr(begin, path.find('/', begin) - begin);
  if (first != "v1" && first != "metrics") return std::nullopt;
  auto unauthorized = [](const std::string& code, const std::string& message) {
    Response r = error_response(401, code, message);
    r.headers.emplace_back("WWW-Authenticate", "Bearer realm=\"fusiond\"");
    return r;
  };
  const std::string prefix = "Bearer ";
  if (authorization.empty())
    return unauthorized("unauthorized", "this server needs 'Authorization: Bearer TOKEN'");
  if (authorization.size() <= prefix.size() || authorization.compare(0, prefix.size(), prefix) != 0)
    return unauthorized("unauthorized", "the Authorization header is not 'Bearer TOKEN'");
  std::string token = authorization.substr(prefix.size());
  while (!token.empty() && token.back() == ' ') token.pop_back();
  const auto access = tokens->find(token);
  if (!access) return unauthorized("invalid_token", "the token is not known to this server");
  const bool write = method != "GET" && method != "HEAD";
  if (write && *access != Access::Write)
    return error_response(403, "forbidden",
                          method + " " + path + " needs a write token; this one is read-only");
  return std::nullopt;
}

bool is_loopback(const std::string& host) {
  return host == "localhost" || host == "::1" || host == "[::1]" || host.rfind("127.", 0) == 0;
}

}  // namespace fusion::http
