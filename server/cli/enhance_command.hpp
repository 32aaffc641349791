#pragma once
// `fusion enhance INPUT -o OUTPUT`: the enhancement chain on a mesh file.

#include <functional>
#include <string>

#include "server/pipeline/enhance.hpp"

namespace fusion::cli {

int run_enhance(int argc, char** argv);

/// The enhancement options shared by `enhance` and `reconstruct`: applies `flag` (reading its
/// value through `value()`) and returns true, or returns false for a flag that is not one of them.
bool parse_enhance_option(const std::string& flag, const std::function<std::string()>& value,
                          pipeline::EnhanceOptions& options);

/// Their help text.
extern const char* const kEnhanceOptionsHelp;

}  // namespace fusion::cli
