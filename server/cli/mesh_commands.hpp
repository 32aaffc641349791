#pragma once
// `fusion mesh-info` and `fusion convert`.

namespace fusion::cli {

int run_mesh_info(int argc, char** argv);
int run_convert(int argc, char** argv);

}  // namespace fusion::cli
