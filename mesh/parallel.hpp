#pragma once
// The one parallel loop of mesh/: fixed chunks handed out to a few threads (the caller's
// included), with the error of the lowest failing chunk rethrown, so that what is reported is the
// first failure in index order whatever the number of threads.

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <system_error>
#include <thread>
#include <vector>

namespace fusion::mesh::parallel {

/// The hardware's threads, at most `cap` (at least 1).
inline unsigned hardware_threads(unsigned cap) {
  return std::max(1u, std::min(std::thread::hardware_concurrency(), cap));
}

/// Runs fn(chunk_index, begin, end) over [0, n) in chunks of `chunk` elements, each chunk once,
/// on up to `threads` threads (fewer when there are fewer chunks or no more can be started).
template <typename Fn>
void for_chunks(std::size_t n, std::size_t chunk, unsigned threads, const Fn& fn) {
  const std::size_t chunks = (n + chunk - 1) / chunk;
  if (chunks == 0) return;
  if (chunks == 1) {
    fn(std::size_t(0), std::size_t(0), n);
    return;
  }
  const std::size_t used = std::min<std::size_t>(chunks, std::max(1u, threads));
  std::atomic<std::size_t> next{0};
  std::mutex mutex;
  std::exception_ptr error;
  std::size_t error_chunk = chunks;
  auto work = [&] {
    for (std::size_t c; (c = next.fetch_add(1)) < chunks;) {
      try {
        fn(c, c * chunk, std::min(n, (c + 1) * chunk));
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (c < error_chunk) {
          error_chunk = c;
          error = std::current_exception();
        }
      }
    }
  };
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < used; ++t) {
    try {
      pool.emplace_back(work);
    } catch (const std::system_error&) {
      break;  // fewer threads then
    }
  }
  work();
  for (std::thread& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace fusion::mesh::parallel
