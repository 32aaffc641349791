#pragma once
// Microsoft 7-Scenes and tsdf-fusion (Zeng et al.) folders: frame-NNNNNN.depth.png (16-bit
// millimetres; 0 and 65535 invalid), frame-NNNNNN.color.png or .color.jpg, frame-NNNNNN.pose.txt
// (4x4 camera-to-world, 16 numbers) and an optional camera-intrinsics.txt (3x3 K).

#include <filesystem>
#include <memory>
#include <optional>

#include "proto/frame.hpp"
#include "server/ingest/frame_source.hpp"
#include "server/ingest/open_dataset.hpp"

namespace fusion::ingest {

/// 7-Scenes' published calibration; used when there is no camera-intrinsics.txt.
inline constexpr proto::Intrinsics kSevenScenesDefaultIntrinsics{
    .fx = 585.0f, .fy = 585.0f, .cx = 320.0f, .cy = 240.0f};
inline constexpr float kSevenScenesDepthScale = 1000.0f;
/// Frames carry no time; frame N gets timestamp N (the frame index), so that trajectory files
/// name frames as the dataset does and timestamps still match ground truth exactly.

/// Whether `dir` holds at least one frame-<digits>.depth.png.
bool looks_like_seven_scenes(const std::filesystem::path& dir);

/// Reads a 4x4 pose file (16 blank- or newline-separated numbers, row-major). nullopt when the
/// numbers are not finite (some exports write -inf for lost tracking); DatasetError naming the
/// file when it is missing or malformed.
std::optional<proto::Pose> read_pose_file(const std::filesystem::path& path);

/// Reads camera-intrinsics.txt: K as 3 lines of 3 numbers (fx 0 cx / 0 fy cy / 0 0 1).
proto::Intrinsics read_camera_intrinsics(const std::filesystem::path& path);

/// Lists the frames of `dir` by index (gaps allowed), their colour images and poses. Pose files
/// are read here; when some frames have one, every frame must (DatasetError naming the missing
/// file); when none has, the dataset has no poses.
DatasetIndex index_seven_scenes(const std::filesystem::path& dir, const DatasetOptions& options);

/// A lazy reader over index_seven_scenes(dir, options).
std::unique_ptr<FrameSource> open_seven_scenes(const std::filesystem::path& dir,
                                               const DatasetOptions& options = {});

}  // namespace fusion::ingest
