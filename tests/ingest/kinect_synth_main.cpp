// kinect_synth OUT.kcap [--frames N]: writes a synthetic Kinect capture of test::room() seen
// from N cameras on a short line (default 3), 640x480 depth and colour, for the CLI tests.

#include <cstdlib>
#include <iostream>
#include <string>

#include "tests/support/kinect_synth.hpp"
#include "tests/support/synthetic.hpp"

int main(int argc, char** argv) {
  using namespace fusion;
  if (argc != 2 && !(argc == 4 && std::string(argv[2]) == "--frames")) {
    std::cerr << "usage: kinect_synth OUT.kcap [--frames N]\n";
    return 2;
  }
  const int n = argc == 4 ? std::atoi(argv[3]) : 3;
  if (n < 1) {
    std::cerr << "kinect_synth: --frames must be positive\n";
    return 2;
  }
  try {
    const auto poses = test::line({0.9, 0.9, 0.7}, {0.86, 0.93, 0.71}, {0.2, 0.2, 0.15}, n);
    test::RenderOptions ro;
    ro.depth_scale = 1000;
    ro.max_steps = 256;
    const auto frames = test::render_sequence(test::room(), test::kinect_intrinsics(), poses, ro);
    ingest::kinect::CaptureInfo info;
    info.software = "kinect_synth";
    const std::size_t records = test::write_capture(argv[1], frames, info, true);
    std::cout << records << " records\n";
  } catch (const std::exception& e) {
    std::cerr << "kinect_synth: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
