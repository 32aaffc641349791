# The libFuzzer targets of tests/fuzz: a clang project of its own (the product builds with g++),
# configured and built into <build>/fuzz as an ExternalProject whenever the main build runs, and
# a ctest per target that fuzzes it for a few seconds from its seeds (run_target.sh).
#   FUSION_FUZZ=AUTO (default): on when a clang++ that links -fsanitize=fuzzer is found
#   FUSION_FUZZ=ON: required (configuration fails without it); OFF: skipped
# FUSION_FUZZ_SECONDS sets how long each ctest fuzzes.
set(FUSION_FUZZ AUTO CACHE STRING "Build and run the libFuzzer targets: AUTO, ON or OFF")
set(FUSION_FUZZ_SECONDS 5 CACHE STRING "Seconds each fuzz.* test fuzzes")
set(FUSION_FUZZ_TARGETS image frame_stream spec mesh kinect_packets kcap)

if(FUSION_FUZZ STREQUAL "OFF")
  return()
endif()
find_program(FUSION_FUZZ_CXX NAMES clang++ clang++-14)
set(_fuzz_ok FALSE)
if(FUSION_FUZZ_CXX)
  execute_process(
    COMMAND ${FUSION_FUZZ_CXX} -fsanitize=fuzzer,address,undefined
            ${CMAKE_CURRENT_LIST_DIR}/probe.cpp -o ${CMAKE_CURRENT_BINARY_DIR}/fuzz_probe
    RESULT_VARIABLE _fuzz_rc OUTPUT_QUIET ERROR_VARIABLE _fuzz_err)
  if(_fuzz_rc EQUAL 0)
    set(_fuzz_ok TRUE)
  endif()
endif()
if(NOT _fuzz_ok)
  if(FUSION_FUZZ STREQUAL "ON")
    message(FATAL_ERROR "FUSION_FUZZ=ON but no clang++ links -fsanitize=fuzzer "
                        "(install the Debian packages clang and libclang-rt-14-dev). ${_fuzz_err}")
  endif()
  message(STATUS "fuzz targets: skipped (no clang++ with libFuzzer; Debian packages clang, "
                 "libclang-rt-14-dev)")
  return()
endif()
message(STATUS "fuzz targets: ${FUSION_FUZZ_CXX} into ${PROJECT_BINARY_DIR}/fuzz")

include(ExternalProject)
ExternalProject_Add(fusion_fuzz
  SOURCE_DIR ${CMAKE_CURRENT_LIST_DIR}
  BINARY_DIR ${PROJECT_BINARY_DIR}/fuzz
  CMAKE_ARGS -DCMAKE_CXX_COMPILER=${FUSION_FUZZ_CXX}
  # Parallelism as the caller's: CMAKE_BUILD_PARALLEL_LEVEL in the environment, else the tool's.
  BUILD_COMMAND ${CMAKE_COMMAND} --build <BINARY_DIR>
  INSTALL_COMMAND ""
  BUILD_ALWAYS ON  # the sources live outside the sub-project's view of what changed
  EXCLUDE_FROM_ALL OFF)

foreach(t ${FUSION_FUZZ_TARGETS})
  add_test(NAME fuzz.${t}
           COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/run_target.sh ${PROJECT_BINARY_DIR}/fuzz/fuzz_${t}
                   ${CMAKE_CURRENT_LIST_DIR}/corpus/${t} ${FUSION_FUZZ_SECONDS})
  set_tests_properties(fuzz.${t} PROPERTIES TIMEOUT 120)
endforeach()
