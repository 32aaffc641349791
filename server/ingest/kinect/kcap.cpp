#include "server/ingest/kinect/kcap.hpp"

#include <cerrno>
#include <cstring>
#include <system_error>

#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {
namespace {

std::uint32_t u32le(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
         static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24;
}
std::uint64_t u64le(const std::uint8_t* p) {
  return static_cast<std::uint64_t>(u32le(p)) | static_cast<std::uint64_t>(u32le(p + 4)) << 32;
}
void put32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put64(std::uint8_t* p, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}

std::string record_where(const std::string& file, std::uint64_t index, std::uint64_t offset) {
  return file + ": record " + std::to_string(index) + " (byte " + std::to_string(offset) + ")";
}

}  // namespace

KcapRecord parse_record_header(std::span<const std::uint8_t> b, const std::string& file,
                               std::uint64_t index, std::uint64_t offset) {
  const auto fail = [&](const std::string& why) {
    throw KcapError(record_where(file, index, offset) + ": " + why);
  };
  if (b.size() < kKcapRecordHeaderBytes) fail("truncated record header");
  KcapRecord r;
  r.endpoint = b[0];
  r.length = u32le(b.data() + 4);
  r.host_ns = u64le(b.data() + 8);
  r.index = index;
  r.offset = offset;
  if (r.endpoint != kEndpointVideo && r.endpoint != kEndpointDepth) {
    char hex[8];
    std::snprintf(hex, sizeof hex, "0x%02x", r.endpoint);
    fail(std::string("unknown endpoint ") + hex + " (expected 0x81 video or 0x82 depth)");
  }
  if (b[1] != 0 || b[2] != 0 || b[3] != 0) fail("reserved bytes are not zero");
  if (r.length > kKcapMaxRecordBytes)
    fail("length " + std::to_string(r.length) + " exceeds the " +
         std::to_string(kKcapMaxRecordBytes) + "-byte limit");
  return r;
}

KcapWriter::KcapWriter(const std::filesystem::path& path, const nlohmann::json& metadata)
    : path_(path) {
  if (!metadata.is_object()) throw std::invalid_argument("kcap metadata must be a JSON object");
  const std::string json = metadata.dump();
  if (json.size() > kKcapMaxJsonBytes)
    throw std::invalid_argument("kcap metadata is " + std::to_string(json.size()) +
                                " bytes, over the limit");
  file_ = std::fopen(path.c_str(), "wb");
  if (!file_) throw std::runtime_error(path.string() + ": cannot create: " + std::strerror(errno));
  std::uint8_t header[kKcapHeaderBytes] = {'K', 'C', 'A', 'P'};
  put32(header + 4, kKcapVersion);
  put32(header + 8, static_cast<std::uint32_t>(json.size()));
  if (std::fwrite(header, 1, sizeof header, file_) != sizeof header ||
      std::fwrite(json.data(), 1, json.size(), file_) != json.size())
    throw std::runtime_error(path.string() + ": write error: " + std::strerror(errno));
  bytes_ = sizeof header + json.size();
}

KcapWriter::~KcapWriter() {
  try {
    close();
  } catch (...) {
  }
}

void KcapWriter::write(std::uint8_t endpoint, std::uint64_t host_ns,
                       std::span<const std::uint8_t> packet) {
  if (endpoint != kEndpointVideo && endpoint != kEndpointDepth)
    throw std::invalid_argument("kcap: endpoint must be 0x81 or 0x82");
  if (packet.size() > kKcapMaxRecordBytes)
    throw std::invalid_argument("kcap: packet of " + std::to_string(packet.size()) +
                                " bytes is over the record limit");
  if (!file_) throw std::runtime_error(path_.string() + ": already closed");
  std::uint8_t header[kKcapRecordHeaderBytes] = {endpoint};
  put32(header + 4, static_cast<std::uint32_t>(packet.size()));
  put64(header + 8, host_ns);
  if (std::fwrite(header, 1, sizeof header, file_) != sizeof header ||
      std::fwrite(packet.data(), 1, packet.size(), file_) != packet.size())
    throw std::runtime_error(path_.string() + ": write error: " + std::strerror(errno));
  ++records_;
  bytes_ += sizeof header + packet.size();
}

void KcapWriter::close() {
  if (!file_) return;
  std::FILE* f = file_;
  file_ = nullptr;
  const bool ok = std::fflush(f) == 0;
  const int err = errno;
  if (std::fclose(f) != 0 || !ok)
    throw std::runtime_error(path_.string() + ": write error: " + std::strerror(err));
}

KcapReader::KcapReader(const std::filesystem::path& path) : path_(path) {
  const std::string name = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw KcapError(
        name + (std::filesystem::exists(path, ec) ? ": not a regular file" : ": no such file"));
  file_size_ = std::filesystem::file_size(path, ec);
  file_ = std::fopen(path.c_str(), "rb");
  if (!file_) throw KcapError(name + ": cannot open: " + std::strerror(errno));
  // The destructor does not run for a constructor that throws: close the file on the way out.
  try {
    std::uint8_t header[kKcapHeaderBytes];
    const std::size_t got = std::fread(header, 1, sizeof header, file_);
    if (got < 4 || std::memcmp(header, "KCAP", 4) != 0)
      throw KcapError(name + ": not a Kinect capture (does not start with \"KCAP\")");
    if (got < sizeof header) throw KcapError(name + ": truncated header");
    const std::uint32_t version = u32le(header + 4), json_bytes = u32le(header + 8);
    if (version != kKcapVersion)
      throw KcapError(name + ": version " + std::to_string(version) +
                      " is not supported (this reader knows version 1)");
    if (json_bytes > kKcapMaxJsonBytes)
      throw KcapError(name + ": metadata length " + std::to_string(json_bytes) +
                      " exceeds the 1 MiB limit");
    if (sizeof header + json_bytes > file_size_)
      throw KcapError(name + ": truncated metadata (" + std::to_string(json_bytes) +
                      " bytes announced, " + std::to_string(file_size_ - sizeof header) +
                      " in the file)");
    std::string json(json_bytes, '\0');
    if (std::fread(json.data(), 1, json_bytes, file_) != json_bytes)
      throw KcapError(name + ": read error in the metadata");
    if (json_bytes == 0) {
      metadata_ = nlohmann::json::object();
    } else {
      try {
        metadata_ = nlohmann::json::parse(json);
      } catch (const nlohmann::json::exception& e) {
        throw KcapError(name + ": metadata is not valid JSON: " + e.what());
      }
      if (!metadata_.is_object()) throw KcapError(name + ": metadata is not a JSON object");
    }
    offset_ = sizeof header + json_bytes;
  } catch (...) {
    std::fclose(file_);
    file_ = nullptr;
    throw;
  }
}

KcapReader::~KcapReader() {
  if (file_) std::fclose(file_);
}

bool KcapReader::next(KcapRecord& record, std::vector<std::uint8_t>& packet) {
  if (offset_ == file_size_) return false;
  const std::string name = path_.string();
  std::uint8_t header[kKcapRecordHeaderBytes];
  const std::size_t got = std::fread(header, 1, sizeof header, file_);
  if (got < sizeof header)
    throw KcapError(record_where(name, index_, offset_) + ": truncated record header (" +
                    std::to_string(got) + " of 16 bytes)");
  record = parse_record_header(header, name, index_, offset_);
  packet.resize(record.length);
  const std::size_t body = std::fread(packet.data(), 1, record.length, file_);
  if (body < record.length)
    throw KcapError(record_where(name, index_, offset_) + ": truncated packet (" +
                    std::to_string(body) + " of " + std::to_string(record.length) + " bytes)");
  offset_ += sizeof header + record.length;
  ++index_;
  return true;
}

bool is_kcap_file(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return false;
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  char magic[4] = {};
  const bool yes = std::fread(magic, 1, 4, f) == 4 && std::memcmp(magic, "KCAP", 4) == 0;
  std::fclose(f);
  return yes;
}

}  // namespace fusion::ingest::kinect
