#include "server/cli/args.hpp"

#include <charconv>
#include <cmath>
#include <stdexcept>

namespace fusion::cli {
namespace {

template <typename T>
T parse_number(const std::string& flag, const std::string& text, const char* what) {
  T v{};
  auto [p, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  bool ok = ec == std::errc() && p == text.data() + text.size() && !text.empty();
  if constexpr (std::is_floating_point_v<T>) ok = ok && std::isfinite(v);
  if (!ok) throw std::invalid_argument(flag + ": '" + text + "' is not " + what);
  return v;
}

}  // namespace

float parse_float(const std::string& flag, const std::string& text) {
  return parse_number<float>(flag, text, "a number");
}

double parse_double(const std::string& flag, const std::string& text) {
  return parse_number<double>(flag, text, "a number");
}

int parse_int(const std::string& flag, const std::string& text) {
  return parse_number<int>(flag, text, "an integer");
}

std::array<float, 3> parse_vec3(const std::string& flag, const std::string& text) {
  std::array<float, 3> out{};
  std::size_t start = 0;
  for (int i = 0; i < 3; ++i) {
    std::size_t comma = text.find(',', start);
    if ((i < 2) != (comma != std::string::npos))
      throw std::invalid_argument(flag + " needs three comma-separated numbers, got '" + text +
                                  "'");
    out[i] = parse_float(flag, text.substr(start, comma - start));
    start = comma + 1;
  }
  return out;
}

}  // namespace fusion::cli
