#pragma once
// Durable file writes for the store: a file is acknowledged only after its bytes and its name
// reached the disk. The order is: write a temporary beside the target, fsync it, rename it over
// the target, fsync the directory. A crash at any point leaves either no file or the whole file
// (plus, at worst, a stray temporary that Store::recover() removes).

#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace fusion::store {

/// A write failed because the disk, or the user's quota, is full (ENOSPC, EDQUOT, SQLITE_FULL):
/// the API answers 507 insufficient_storage and /readyz says not ready until there is room.
class StorageFull : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Throws "<path>: <what>: <errno text>": StorageFull for ENOSPC and EDQUOT, std::runtime_error
/// for any other errno.
[[noreturn]] void throw_io_error(const std::string& what, const std::filesystem::path& path,
                                 int err);

/// Called with the name of each step just before it runs ("write", "fsync", "rename",
/// "fsync-dir"; the store adds "commit" and "committed"): tests record the order or fake a crash
/// between two steps by throwing or exiting from it.
using StepHook = std::function<void(std::string_view step)>;

/// Writes `bytes` to `path` durably in the order above. Throws std::runtime_error (StorageFull
/// when the disk is full) naming the file and the errno text on any failure (the temporary is
/// removed then).
void write_durable(const std::filesystem::path& path, std::string_view bytes,
                   const StepHook& hook = {});

/// The second half of write_durable for a temporary someone else wrote: fsync `tmp`, rename it
/// to `path`, fsync the directory.
void commit_durable(const std::filesystem::path& tmp, const std::filesystem::path& path,
                    const StepHook& hook = {});

/// fsyncs a directory (after creating, renaming or removing entries in it).
void fsync_dir(const std::filesystem::path& dir);

/// Reads a whole file; std::runtime_error naming it when it cannot be read.
std::string read_file(const std::filesystem::path& path);

}  // namespace fusion::store
