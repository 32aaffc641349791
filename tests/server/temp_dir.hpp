#pragma once
// The scratch paths of the fusiond tests: one per process and test, so that tests run side by
// side (ctest -j) never share one, and a test run again starts from an empty folder.

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

namespace fusion::test {

/// <temp>/fusiond-<what>-<pid>-<the running test's name>; nothing is created or removed.
inline std::filesystem::path temp_path(const std::string& what) {
  return std::filesystem::temp_directory_path() /
         ("fusiond-" + what + "-" + std::to_string(::getpid()) + "-" +
          ::testing::UnitTest::GetInstance()->current_test_info()->name());
}

/// temp_path(what) with whatever an earlier run left there removed.
inline std::filesystem::path fresh_temp_path(const std::string& what) {
  std::filesystem::path p = temp_path(what);
  std::filesystem::remove_all(p);
  return p;
}

}  // namespace fusion::test
