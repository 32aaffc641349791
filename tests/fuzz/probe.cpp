// Configure-time probe (Fuzz.cmake): compiles and links only where clang has libFuzzer and the
// sanitizers' runtimes (Debian: clang, libclang-rt-14-dev).
#include <cstddef>
#include <cstdint>
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t*, std::size_t) { return 0; }
