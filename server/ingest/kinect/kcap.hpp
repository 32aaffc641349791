#pragma once
// The .kcap capture format (proto/kcap.md): a header ("KCAP", u32le version 1, u32le JSON
// length, JSON metadata) and then one record per isochronous packet as received (u8 endpoint,
// three zero bytes, u32le length, u64le host time in ns, the packet). Reading checks every
// record; a truncated or corrupt file throws KcapError naming the record and its byte offset.

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/ingest/frame_source.hpp"

namespace fusion::ingest::kinect {

inline constexpr std::uint32_t kKcapVersion = 1;
inline constexpr std::size_t kKcapHeaderBytes = 12;        // magic, version, JSON length
inline constexpr std::size_t kKcapRecordHeaderBytes = 16;  // endpoint, zeros, length, time
inline constexpr std::uint32_t kKcapMaxJsonBytes = 1u << 20;
/// Larger records are corrupt: an isochronous packet is at most 3 x 1024 bytes on USB 2.0.
inline constexpr std::uint32_t kKcapMaxRecordBytes = 1u << 16;

/// A capture that cannot be read: "scan.kcap: record 1234 (byte 56789): length 70000 exceeds
/// the 65536-byte limit". A DatasetError, so readers report it like any bad dataset.
class KcapError : public DatasetError {
 public:
  using DatasetError::DatasetError;
};

/// One record's header, its number in the file (0-based) and where it starts.
struct KcapRecord {
  std::uint8_t endpoint = 0;
  std::uint32_t length = 0;
  std::uint64_t host_ns = 0;
  std::uint64_t index = 0;
  std::uint64_t offset = 0;  // byte offset of the record header in the file
};

/// Parses the record header at `bytes` (at least 16 of them). `index` and `offset` only go
/// into the error message and the result. Throws KcapError for an unknown endpoint, non-zero
/// reserved bytes or an oversize length.
KcapRecord parse_record_header(std::span<const std::uint8_t> bytes, const std::string& file,
                               std::uint64_t index, std::uint64_t offset);

/// Writes a capture: the header at construction, then records. Not thread-safe.
class KcapWriter {
 public:
  /// Creates (or truncates) `path` and writes the header with `metadata` (a JSON object).
  KcapWriter(const std::filesystem::path& path, const nlohmann::json& metadata);
  ~KcapWriter();
  KcapWriter(const KcapWriter&) = delete;
  KcapWriter& operator=(const KcapWriter&) = delete;

  /// Appends one packet; std::invalid_argument for an endpoint other than 0x81 / 0x82 or an
  /// oversize packet, std::runtime_error naming the file when writing fails.
  void write(std::uint8_t endpoint, std::uint64_t host_ns, std::span<const std::uint8_t> packet);
  /// Flushes and closes; throws when the data did not reach the file. Called by the destructor
  /// too (which swallows the error).
  void close();
  std::uint64_t records() const { return records_; }
  std::uint64_t bytes() const { return bytes_; }

 private:
  std::filesystem::path path_;
  std::FILE* file_ = nullptr;
  std::uint64_t records_ = 0, bytes_ = 0;
};

/// Reads a capture sequentially. Opening reads and checks the header.
class KcapReader {
 public:
  explicit KcapReader(const std::filesystem::path& path);
  ~KcapReader();
  KcapReader(const KcapReader&) = delete;
  KcapReader& operator=(const KcapReader&) = delete;

  const nlohmann::json& metadata() const { return metadata_; }
  std::uint64_t file_size() const { return file_size_; }
  /// Reads the next record and its packet; false at the end of the file. KcapError at a
  /// truncated or corrupt record.
  bool next(KcapRecord& record, std::vector<std::uint8_t>& packet);

 private:
  std::filesystem::path path_;
  std::FILE* file_ = nullptr;
  nlohmann::json metadata_;
  std::uint64_t file_size_ = 0, offset_ = 0, index_ = 0;
};

/// Whether `path` is a regular file that starts with "KCAP".
bool is_kcap_file(const std::filesystem::path& path);

}  // namespace fusion::ingest::kinect
