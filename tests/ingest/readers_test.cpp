// Dataset readers on synthetic folders written here (TUM RGB-D, 7-Scenes / tsdf-fusion), layout
// detection, intrinsics parsing, and, when present, the real TUM fr1/xyz sample.

#include <gtest/gtest.h>

#include <cstddef>
#include <cstdio>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "server/ingest/frame_source.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/open_dataset.hpp"
#include "server/ingest/seven_scenes.hpp"
#include "server/ingest/tum.hpp"
#include "tests/ingest/test_jpeg.hpp"

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;

// A fresh folder per test, removed afterwards.
class ReadersTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("fusion_readers_test_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
};

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// Expects `f` to throw E whose message contains every one of `parts`.
template <typename E, typename F>
void expect_error(F&& f, const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "nothing thrown (expected an error mentioning " << parts.front() << ")";
  } catch (const E& e) {
    for (const auto& part : parts)
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos)
          << "message \"" << e.what() << "\" lacks \"" << part << "\"";
  }
}

bool any_warning_has(const FrameSource& source, const std::vector<std::string>& parts) {
  for (const std::string& w : source.warnings()) {
    if (std::all_of(parts.begin(), parts.end(),
                    [&](const std::string& p) { return w.find(p) != std::string::npos; }))
      return true;
  }
  return false;
}

void write_jpeg(const fs::path& path, const Image8& image) {
  write_text(path, test::libjpeg_encode(image.width, image.height, 3, image.pixels));
}

Image8 flat_rgb(std::uint32_t w, std::uint32_t h, std::uint8_t r, std::uint8_t g, std::uint8_t b) {
  Image8 image{w, h, 3, {}};
  for (std::uint32_t i = 0; i < w * h; ++i) image.pixels.insert(image.pixels.end(), {r, g, b});
  return image;
}

std::string fixed(double v, int digits) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.*f", digits, v);
  return buffer;
}

// Row-major rotation about z by `angle` with translation t.
proto::Pose pose_z(double angle, double tx, double ty, double tz) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {c, -s, 0, tx, s, c, 0, ty, 0, 0, 1, tz, 0, 0, 0, 1};
}

void expect_pose_near(const std::optional<proto::Pose>& actual, const proto::Pose& expected,
                      double tolerance) {
  ASSERT_TRUE(actual.has_value());
  for (int i = 0; i < 16; ++i) EXPECT_NEAR((*actual)[i], expected[i], tolerance) << "element " << i;
}

// ---------------------------------------------------------------------------------------------
// TUM RGB-D

constexpr std::uint32_t kTumW = 8, kTumH = 6;
constexpr int kTumFrames = 5;

double tum_depth_time(int i) {
  return 100.0 + 0.033 * i;
}
std::uint16_t tum_depth_value(int i, std::uint32_t x, std::uint32_t y) {
  return static_cast<std::uint16_t>(1000 * (i + 1) + 10 * y + x);
}
std::uint8_t tum_red(int i) {
  return static_cast<std::uint8_t>(40 * i + 10);
}

// Ground truth: translation (t-100, 2(t-100), 1), rotation about z by (t-100)/2 radians.
proto::Pose tum_truth(double t) {
  return pose_z(0.5 * (t - 100), t - 100, 2 * (t - 100), 1);
}

// Five depth frames 33 ms apart; colour 10 ms after each, except frame 3, which has none within
// 20 ms. Ground truth at 100 Hz from 99.9 s to `gt_end`, every other quaternion negated.
void write_tum(const fs::path& dir, double gt_end = 100.3) {
  fs::create_directories(dir / "rgb");
  fs::create_directories(dir / "depth");
  std::string depth_txt = "# depth maps\n# file: 'synthetic.bag'\n# timestamp filename\n";
  std::string rgb_txt = "# color images\r\n# file: 'synthetic.bag'\r\n\r\n# timestamp filename\r\n";
  for (int i = 0; i < kTumFrames; ++i) {
    const std::string td = fixed(tum_depth_time(i), 6);
    Image16 depth{kTumW, kTumH, {}};
    for (std::uint32_t y = 0; y < kTumH; ++y)
      for (std::uint32_t x = 0; x < kTumW; ++x) depth.pixels.push_back(tum_depth_value(i, x, y));
    write_png16(dir / "depth" / (td + ".png"), depth);
    depth_txt += td + " depth/" + td + ".png\n";
    if (i == 3) continue;
    const std::string tc = fixed(tum_depth_time(i) + 0.010, 6);
    Image8 color{kTumW, kTumH, 3, {}};
    for (std::uint32_t y = 0; y < kTumH; ++y)
      for (std::uint32_t x = 0; x < kTumW; ++x)
        color.pixels.insert(color.pixels.end(), {tum_red(i), static_cast<std::uint8_t>(10 * x),
                                                 static_cast<std::uint8_t>(10 * y)});
    write_png(dir / "rgb" / (tc + ".png"), color);
    rgb_txt += tc + "\trgb/" + tc + ".png\r\n";
  }
  write_text(dir / "depth.txt", depth_txt);
  write_text(dir / "rgb.txt", rgb_txt);

  std::string gt = "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n";
  for (int k = 0; 99.9 + 0.01 * k <= gt_end + 1e-9; ++k) {
    const double t = 99.9 + 0.01 * k, a = 0.5 * (t - 100), sign = k % 2 ? -1 : 1;
    gt += fixed(t, 4) + " " + fixed(t - 100, 9) + " " + fixed(2 * (t - 100), 9) + " 1 0 0 " +
          fixed(sign * std::sin(a / 2), 12) + " " + fixed(sign * std::cos(a / 2), 12) + "\n";
  }
  write_text(dir / "groundtruth.txt", gt);
}

TEST_F(ReadersTest, TumPairsColourPosesAndDepth) {
  const fs::path dir = dir_ / "synthetic_tum";
  write_tum(dir);
  const auto source = open_dataset(dir, {});
  ASSERT_EQ(source->size(), 5u);
  EXPECT_EQ(source->name(), "synthetic_tum");
  EXPECT_TRUE(source->has_poses());
  const proto::Intrinsics& k = source->intrinsics();
  EXPECT_EQ(k.width, kTumW);
  EXPECT_EQ(k.height, kTumH);
  EXPECT_FLOAT_EQ(k.fx, 525.0f);
  EXPECT_FLOAT_EQ(k.fy, 525.0f);
  EXPECT_FLOAT_EQ(k.cx, 319.5f);
  EXPECT_FLOAT_EQ(k.cy, 239.5f);

  for (int i = 0; i < kTumFrames; ++i) {
    SCOPED_TRACE("frame " + std::to_string(i));
    const proto::Frame f = source->frame(i);
    EXPECT_NEAR(f.timestamp, tum_depth_time(i), 1e-9);
    EXPECT_FLOAT_EQ(f.depth_scale, 5000.0f);
    EXPECT_EQ(f.intrinsics.width, kTumW);
    ASSERT_EQ(f.depth.size(), kTumW * kTumH);
    for (std::uint32_t y = 0; y < kTumH; ++y)
      for (std::uint32_t x = 0; x < kTumW; ++x)
        EXPECT_EQ(f.depth[y * kTumW + x], tum_depth_value(i, x, y));
    if (i == 3) {
      EXPECT_TRUE(f.color.empty());
    } else {
      ASSERT_EQ(f.color.size(), kTumW * kTumH * 3);
      EXPECT_EQ(f.color[0], tum_red(i));  // paired with its own colour, not a neighbour's
      EXPECT_EQ(f.color[(5 * kTumW + 7) * 3 + 1], 70);
      EXPECT_EQ(f.color[(5 * kTumW + 7) * 3 + 2], 50);
    }
    // Interpolated (not the nearest sample, which is up to 5 ms away).
    expect_pose_near(f.T_world_camera, tum_truth(tum_depth_time(i)), 1e-6);
  }

  const auto warnings = source->warnings();
  EXPECT_EQ(warnings.size(), 2u);
  EXPECT_TRUE(any_warning_has(*source, {"1 of 5", "no colour", "0.020 s"}));
  EXPECT_TRUE(any_warning_has(*source, {"8x6", "default intrinsics"}));
}

TEST_F(ReadersTest, TumOptionsAndMissingGroundTruth) {
  const fs::path dir = dir_ / "tum";
  write_tum(dir, 100.11);  // frame 4 (100.132 s) is 22 ms past the last sample

  DatasetOptions options;
  options.intrinsics = parse_intrinsics("517.3,516.5,318.6,255.3");
  options.max_color_time_difference = 0.05;
  const auto source = open_tum(dir, options);
  EXPECT_FALSE(source->has_poses());
  EXPECT_FLOAT_EQ(source->intrinsics().fx, 517.3f);
  EXPECT_FLOAT_EQ(source->intrinsics().cy, 255.3f);
  EXPECT_EQ(source->intrinsics().width, kTumW);
  EXPECT_TRUE(source->frame(3).T_world_camera.has_value());
  EXPECT_FALSE(source->frame(4).T_world_camera.has_value());
  EXPECT_TRUE(any_warning_has(*source, {"1 of 5", "ground-truth pose"}));
  // With 50 ms allowed, frame 3 takes frame 2's colour (24 ms away).
  EXPECT_EQ(source->frame(3).color.at(0), tum_red(2));
  EXPECT_EQ(source->warnings().size(), 1u);

  options.max_frames = 2;
  EXPECT_EQ(open_tum(dir, options)->size(), 2u);

  fs::remove(dir / "groundtruth.txt");
  const auto no_gt = open_tum(dir, options);
  EXPECT_FALSE(no_gt->has_poses());
  EXPECT_FALSE(no_gt->frame(0).T_world_camera.has_value());
  EXPECT_TRUE(no_gt->warnings().empty());
  EXPECT_THROW(no_gt->frame(2), std::out_of_range);
}

TEST_F(ReadersTest, TumErrorsNameTheFile) {
  const fs::path dir = dir_ / "tum";
  write_tum(dir);
  const std::string first = fixed(tum_depth_time(0), 6) + ".png";
  const std::string second = fixed(tum_depth_time(1), 6) + ".png";

  // A depth image of another size.
  write_png16(dir / "depth" / second, Image16{4, 4, std::vector<std::uint16_t>(16, 1)});
  const auto source = open_dataset(dir);
  expect_error<DatasetError>([&] { source->frame(1); }, {second, "4x4", "8x6", first});
  // A corrupt depth image.
  write_text(dir / "depth" / second, "garbage");
  expect_error<ImageError>([&] { source->frame(1); }, {second});
  // A listed file that is not there.
  fs::remove(dir / "depth" / second);
  expect_error<DatasetError>([&] { open_dataset(dir); }, {second, "depth.txt:5"});
  // Malformed lines.
  write_text(dir / "depth.txt", "# header\n100.0 depth/" + first + "\nnot-a-time depth/x.png\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"depth.txt:3", "not-a-time"});
  write_text(dir / "depth.txt", "100.0 depth/" + first + "\n");
  write_text(dir / "groundtruth.txt", "100.0 1 2 3 0 0 0\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"groundtruth.txt:1"});
  write_text(dir / "groundtruth.txt", "100.0 1 2 3 0 0 0 0\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"groundtruth.txt:1", "quaternion"});
  write_text(dir / "depth.txt", "# nothing\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"depth.txt", "no depth images"});
}

TEST_F(ReadersTest, TumListsCannotReachOutsideTheDataset) {
  const fs::path dir = dir_ / "tum";
  write_tum(dir);
  const std::string first = fixed(tum_depth_time(0), 6);
  write_text(dir / "depth.txt", first + " ../../etc/secret.png\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"outside the dataset", "depth.txt:1"});
  write_text(dir / "depth.txt", first + " /etc/secret.png\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"outside the dataset"});
}

TEST(TumTrajectory, PoseAtInterpolatesAndFallsBackToNearest) {
  std::vector<TumPoseSample> trajectory = {
      {1.0, {0, 0, 0}, {0, 0, 0, 1}},
      {1.01, {1, 0, 0}, {0, 0, std::sin(0.05), std::cos(0.05)}},
      {1.5, {5, 0, 0}, {0, 0, 0, 1}},
  };
  expect_pose_near(tum_pose_at(trajectory, 1.005, 0.02), pose_z(0.05, 0.5, 0, 0), 1e-9);
  expect_pose_near(tum_pose_at(trajectory, 1.0, 0.02), pose_z(0, 0, 0, 0), 1e-12);
  // 1.02 lies in a gap: the nearest sample (1.01) is 10 ms away.
  expect_pose_near(tum_pose_at(trajectory, 1.02, 0.02), pose_z(0.1, 1, 0, 0), 1e-9);
  expect_pose_near(tum_pose_at(trajectory, 0.99, 0.02), pose_z(0, 0, 0, 0), 1e-12);
  EXPECT_FALSE(tum_pose_at(trajectory, 1.2, 0.02).has_value());
  EXPECT_FALSE(tum_pose_at(trajectory, 0.9, 0.02).has_value());
  EXPECT_FALSE(tum_pose_at({}, 1.0, 0.02).has_value());
}

// ---------------------------------------------------------------------------------------------
// 7-Scenes / tsdf-fusion

constexpr std::uint32_t kSevenW = 16, kSevenH = 12;

std::string frame_stem(int index) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "frame-%06d", index);
  return buffer;
}

proto::Pose seven_pose(int index) {
  return pose_z(0.1 * index, 0.5 + index, -0.25, 2);
}

// Frames 0, 1 and 3 (a gap), 16x12 depth, 8x6 JPEG colour, a calibration file and poses
// written with tabs and exponents as the datasets do.
void write_seven_scenes(const fs::path& dir, bool jpeg = true) {
  fs::create_directories(dir);
  write_text(dir / "camera-intrinsics.txt", "500 0 7.5\n0 501 5.5\n0 0 1\n");
  for (int index : {0, 1, 3}) {
    const std::string stem = frame_stem(index);
    Image16 depth{kSevenW, kSevenH, {}};
    for (std::uint32_t i = 0; i < kSevenW * kSevenH; ++i)
      depth.pixels.push_back(static_cast<std::uint16_t>(500 + 100 * index + i));
    depth.pixels[5] = 65535;
    depth.pixels[6] = 0;
    write_png16(dir / (stem + ".depth.png"), depth);
    if (jpeg) {
      write_jpeg(dir / (stem + ".color.jpg"),
                 flat_rgb(8, 6, 200, 100, static_cast<std::uint8_t>(50 + index)));
    } else {
      write_png(dir / (stem + ".color.png"),
                flat_rgb(kSevenW, kSevenH, 200, 100, static_cast<std::uint8_t>(50 + index)));
    }
    const proto::Pose p = seven_pose(index);
    std::string text;
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) {
        char number[32];
        std::snprintf(number, sizeof number, "%.7e", p[r * 4 + c]);
        text += number;
        text += c < 3 ? "\t" : "\t\n";
      }
    }
    write_text(dir / (stem + ".pose.txt"), text);
  }
}

TEST_F(ReadersTest, SevenScenesReadsFramesPosesAndCalibration) {
  const fs::path dir = dir_ / "seq-01";
  write_seven_scenes(dir);
  const auto source = open_dataset(dir);
  ASSERT_EQ(source->size(), 3u);
  EXPECT_EQ(source->name(), "seq-01");
  EXPECT_TRUE(source->has_poses());
  const proto::Intrinsics& k = source->intrinsics();
  EXPECT_EQ(k.width, kSevenW);
  EXPECT_EQ(k.height, kSevenH);
  EXPECT_FLOAT_EQ(k.fx, 500);
  EXPECT_FLOAT_EQ(k.fy, 501);
  EXPECT_FLOAT_EQ(k.cx, 7.5);
  EXPECT_FLOAT_EQ(k.cy, 5.5);
  EXPECT_TRUE(source->warnings().empty());

  const int indices[3] = {0, 1, 3};
  for (std::size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE("frame " + std::to_string(indices[i]));
    const proto::Frame f = source->frame(i);
    EXPECT_DOUBLE_EQ(f.timestamp, indices[i]);  // 7-Scenes has no clock: the frame index
    EXPECT_FLOAT_EQ(f.depth_scale, 1000.0f);
    ASSERT_EQ(f.depth.size(), kSevenW * kSevenH);
    EXPECT_EQ(f.depth[5], 0);  // 65535: invalid
    EXPECT_EQ(f.depth[6], 0);
    EXPECT_EQ(f.depth[7], 500 + 100 * indices[i] + 7);
    ASSERT_EQ(f.color.size(), kSevenW * kSevenH * 3);  // resized from 8x6
    for (std::size_t p = 0; p < f.color.size(); p += 3) {
      EXPECT_NEAR(f.color[p], 200, 4);
      EXPECT_NEAR(f.color[p + 1], 100, 4);
      EXPECT_NEAR(f.color[p + 2], 50 + indices[i], 4);
    }
    expect_pose_near(f.T_world_camera, seven_pose(indices[i]), 1e-6);
  }
  // One warning for the whole dataset, however many frames were resized.
  const auto warnings = source->warnings();
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_TRUE(any_warning_has(*source, {"resized", "16x12", "8x6", "frame-000000.color.jpg"}));

  DatasetOptions refuse;
  refuse.color_mismatch = DatasetOptions::ColorMismatch::Refuse;
  expect_error<DatasetError>([&] { open_dataset(dir, refuse)->frame(1); },
                             {"frame-000001.color.jpg", "8x6", "16x12"});
}

TEST_F(ReadersTest, SevenScenesVariants) {
  const fs::path dir = dir_ / "scene";
  write_seven_scenes(dir, /*jpeg=*/false);
  fs::remove(dir / "camera-intrinsics.txt");
  const auto source = open_seven_scenes(dir);
  EXPECT_FLOAT_EQ(source->intrinsics().fx, 585);
  EXPECT_FLOAT_EQ(source->intrinsics().cx, 320);
  const proto::Frame f = source->frame(2);
  ASSERT_EQ(f.color.size(), kSevenW * kSevenH * 3);
  EXPECT_EQ(f.color[2], 53);  // PNG colour of the depth size: exact, not resized
  EXPECT_EQ(source->warnings().size(), 1u);
  EXPECT_TRUE(any_warning_has(*source, {"default intrinsics", "16x12"}));

  DatasetOptions options;
  options.intrinsics = parse_intrinsics("10,11,12,13");
  options.max_frames = 2;
  write_text(dir / "camera-intrinsics.txt", "500 0 7.5\n0 501 5.5\n0 0 1\n");
  const auto overridden = open_seven_scenes(dir, options);
  EXPECT_EQ(overridden->size(), 2u);
  EXPECT_FLOAT_EQ(overridden->intrinsics().fx, 10);
  EXPECT_FLOAT_EQ(overridden->intrinsics().cy, 13);
  EXPECT_TRUE(overridden->warnings().empty());

  // Depth frames of many threads at once.
  std::vector<std::thread> threads;
  std::vector<std::size_t> sizes(8);
  for (int t = 0; t < 8; ++t)
    threads.emplace_back([&, t] { sizes[t] = source->frame(t % 3).depth.size(); });
  for (auto& t : threads) t.join();
  for (std::size_t s : sizes) EXPECT_EQ(s, kSevenW * kSevenH);

  // No pose files at all: frames without poses.
  for (int index : {0, 1, 3}) fs::remove(dir / (frame_stem(index) + ".pose.txt"));
  const auto no_poses = open_seven_scenes(dir);
  EXPECT_FALSE(no_poses->has_poses());
  EXPECT_FALSE(no_poses->frame(0).T_world_camera.has_value());
  EXPECT_TRUE(any_warning_has(*no_poses, {"pose"}));
}

TEST_F(ReadersTest, SevenScenesErrorsNameTheFile) {
  const fs::path dir = dir_ / "scene";
  write_seven_scenes(dir);
  const auto source = open_dataset(dir);

  write_png16(dir / "frame-000003.depth.png", Image16{4, 3, std::vector<std::uint16_t>(12, 9)});
  expect_error<DatasetError>([&] { source->frame(2); }, {"frame-000003.depth.png", "4x3"});
  write_text(dir / "frame-000001.color.jpg", "\xff\xd8\xff broken");
  expect_error<ImageError>([&] { source->frame(1); }, {"frame-000001.color.jpg"});

  write_text(dir / "frame-000001.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"frame-000001.pose.txt", "16"});
  write_text(dir / "frame-000001.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 x\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"frame-000001.pose.txt", "\"x\""});
  fs::remove(dir / "frame-000001.pose.txt");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"frame-000001.pose.txt", "no such file"});

  write_seven_scenes(dir);
  write_text(dir / "camera-intrinsics.txt", "500 0 7.5\n0 501 5.5\n");
  expect_error<DatasetError>([&] { open_dataset(dir); }, {"camera-intrinsics.txt", "3x3"});

  // Lost tracking written as -inf: that frame has no pose, the dataset says so.
  write_seven_scenes(dir);
  std::string lost_text;
  for (int i = 0; i < 16; ++i) lost_text += i % 4 == 3 ? "-inf\n" : "-inf ";
  write_text(dir / "frame-000003.pose.txt", lost_text);
  const auto lost = open_dataset(dir);
  EXPECT_FALSE(lost->has_poses());
  EXPECT_FALSE(lost->frame(2).T_world_camera.has_value());
  EXPECT_TRUE(lost->frame(1).T_world_camera.has_value());
  EXPECT_TRUE(any_warning_has(*lost, {"1 of 3", "non-finite"}));
}

// ---------------------------------------------------------------------------------------------
// Intrinsics text and layout detection

TEST(ParseIntrinsics, AcceptsFourNumbers) {
  const proto::Intrinsics k = parse_intrinsics("525,525,319.5,239.5");
  EXPECT_FLOAT_EQ(k.fx, 525);
  EXPECT_FLOAT_EQ(k.fy, 525);
  EXPECT_FLOAT_EQ(k.cx, 319.5);
  EXPECT_FLOAT_EQ(k.cy, 239.5);
  EXPECT_EQ(k.width, 0u);
  const proto::Intrinsics spaced = parse_intrinsics(" 517.3 , 516.5,\t318.6 ,2.553e2 ");
  EXPECT_FLOAT_EQ(spaced.fx, 517.3f);
  EXPECT_FLOAT_EQ(spaced.cy, 255.3f);
  EXPECT_FLOAT_EQ(parse_intrinsics("+1,2,-3,4").cx, -3);
}

TEST(ParseIntrinsics, RefusesBadText) {
  for (const char* bad :
       {"", "525", "1,2,3", "1,2,3,4,5", "a,b,c,d", "1,,3,4", "0,1,2,3", "1,-1,2,3", "nan,1,2,3",
        "1,inf,2,3", "1e999,1,2,3", "1 2 3 4", "1,2,3,4x", "1;2;3;4"}) {
    SCOPED_TRACE(bad);
    const std::string quoted = std::string(1, '"').append(bad).append(1, '"');
    expect_error<std::invalid_argument>([&] { parse_intrinsics(bad); }, {quoted, "fx,fy,cx,cy"});
  }
}

TEST_F(ReadersTest, OpenDatasetExplainsWhatItExpected) {
  expect_error<DatasetError>([&] { open_dataset(dir_); },
                             {dir_.string(), "not a recognised dataset", "rgb.txt", "depth.txt",
                              "frame-NNNNNN.depth.png", "empty"});
  expect_error<DatasetError>([&] { open_dataset(dir_ / "missing"); }, {"missing", "no such"});
  write_text(dir_ / "file.txt", "x");
  expect_error<DatasetError>([&] { open_dataset(dir_ / "file.txt"); },
                             {"file.txt", "not a directory"});
  write_text(dir_ / "rgb.txt", "# colour only\n");
  expect_error<DatasetError>([&] { open_dataset(dir_); }, {"rgb.txt but no depth.txt"});
  fs::remove(dir_ / "rgb.txt");
  // A 7-Scenes scene folder: its sequences are one level down.
  write_seven_scenes(dir_ / "seq-02");
  write_tum(dir_ / "seq-01");
  expect_error<DatasetError>([&] { open_dataset(dir_); },
                             {"not a recognised dataset", "seq-01 seq-02"});
  EXPECT_TRUE(open_dataset(dir_ / "seq-01")->has_poses());
  EXPECT_EQ(open_dataset(dir_ / "seq-02/")->name(), "seq-02");
}

// ---------------------------------------------------------------------------------------------
// The real TUM sample beside the project, when it is there.

TEST(RealTum, Fr1XyzSample) {
  const fs::path dir = fs::path(__FILE__).parent_path() / "../../../shared/data/tum_fr1_xyz_37";
  if (!fs::exists(dir / "depth.txt"))
    GTEST_SKIP() << "TUM sample not found at " << dir.lexically_normal();
  const auto source = open_dataset(dir);
  ASSERT_EQ(source->size(), 37u);
  EXPECT_TRUE(source->has_poses());
  EXPECT_TRUE(source->warnings().empty());
  EXPECT_EQ(source->intrinsics().width, 640u);
  EXPECT_EQ(source->intrinsics().height, 480u);
  for (std::size_t i : {std::size_t{0}, std::size_t{36}}) {
    SCOPED_TRACE("frame " + std::to_string(i));
    const proto::Frame f = source->frame(i);
    ASSERT_EQ(f.depth.size(), 640u * 480u);
    ASSERT_EQ(f.color.size(), 640u * 480u * 3u);
    EXPECT_FLOAT_EQ(f.depth_scale, 5000.0f);
    const auto valid = std::count_if(f.depth.begin(), f.depth.end(), [](auto d) { return d; });
    EXPECT_GT(valid, 640 * 480 / 2);
    ASSERT_TRUE(f.T_world_camera.has_value());
    const proto::Pose& p = *f.T_world_camera;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        double dot = 0;
        for (int k = 0; k < 3; ++k) dot += p[r * 4 + k] * p[c * 4 + k];
        EXPECT_NEAR(dot, r == c ? 1.0 : 0.0, 1e-6);
      }
    EXPECT_LT(std::fabs(p[3]) + std::fabs(p[7]) + std::fabs(p[11]), 10.0);
  }
  EXPECT_NEAR(source->frame(0).timestamp, 1305031102.160407, 1e-6);
}

}  // namespace
}  // namespace fusion::ingest
