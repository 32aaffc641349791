#pragma once
// Parsing of option values shared by the `fusion` commands: each throws std::invalid_argument
// naming the flag and the text that is not what it wants.

#include <array>
#include <string>

namespace fusion::cli {

float parse_float(const std::string& flag, const std::string& text);
double parse_double(const std::string& flag, const std::string& text);
int parse_int(const std::string& flag, const std::string& text);
std::array<float, 3> parse_vec3(const std::string& flag, const std::string& text);

}  // namespace fusion::cli
