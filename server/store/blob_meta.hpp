#pragma once
// What the store keeps beside a record's blobs so that they describe themselves without the
// database (recover() quarantines blobs whose rows were lost; reimport_quarantine() puts them
// back): scans/<id>/scan.json (name, spec, created) and, per frame, <token>.meta.json
// (timestamp, pose, upload order, the images' file names). Internal to server/store.

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "server/store/record_store.hpp"

namespace fusion::store {

inline constexpr const char* kScanMetaName = "scan.json";
inline constexpr const char* kFrameMetaSuffix = ".meta.json";

/// The token a frame file name starts with ("3fa0c1d2e4b5a6f7.depth.png" -> "3fa0c1d2e4b5a6f7"):
/// the depth, colour and metadata files of one frame share it.
inline std::string frame_token(const std::string& file_name) {
  return file_name.substr(0, file_name.find('.'));
}

/// A frame's metadata blob. `order` sorts frames in the order they were stored.
inline nlohmann::json frame_meta(const FrameRow& row, std::int64_t order) {
  nlohmann::json j = {{"order", order}, {"timestamp", row.timestamp}, {"depth", row.depth_name}};
  if (!row.color_name.empty()) j["color"] = row.color_name;
  if (row.pose) j["pose"] = *row.pose;
  return j;
}

/// A scan's metadata blob.
inline nlohmann::json scan_meta(const Record& r) {
  return {{"name", r.name}, {"spec", r.spec}, {"created", r.created}};
}

}  // namespace fusion::store
