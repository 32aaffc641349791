#pragma once
// `fusion enhance INPUT -o OUTPUT`: the enhancement chain on a mesh file.

namespace fusion::cli {

int run_enhance(int argc, char** argv);

}  // namespace fusion::cli
