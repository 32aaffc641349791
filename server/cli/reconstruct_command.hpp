#pragma once
// `fusion reconstruct DATASET -o OUTDIR`.

namespace fusion::cli {

int run_reconstruct(int argc, char** argv);
/// `fusion ate EST GT`.
int run_ate(int argc, char** argv);

}  // namespace fusion::cli
