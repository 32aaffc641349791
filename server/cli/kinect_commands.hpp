#pragma once
// `fusion capture` (record a live Kinect v1 into a .kcap file) and `fusion kinect-replay`
// (decode a .kcap file into a 7-Scenes-style folder).

namespace fusion::cli {

int run_capture(int argc, char** argv);
int run_kinect_replay(int argc, char** argv);

}  // namespace fusion::cli
