#pragma once
// A GoogleTest check shared by the tests of input validation.

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace fusion::test {

// Expects fn() to throw std::invalid_argument whose message contains every one of `needles`.
template <typename Fn>
void expect_invalid(Fn&& fn, std::vector<std::string> needles) {
  try {
    fn();
    ADD_FAILURE() << "no exception; expected std::invalid_argument mentioning " << needles[0];
  } catch (const std::invalid_argument& e) {
    for (const std::string& needle : needles) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
          << "'" << e.what() << "' lacks '" << needle << "'";
    }
  }
}

}  // namespace fusion::test
