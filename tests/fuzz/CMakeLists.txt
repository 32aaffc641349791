# libFuzzer targets for every parser that takes outside bytes (issue 19, item 12). A project of
# its own, configured with clang (-fsanitize=fuzzer needs it; the product builds with g++): the
# main build drives it as an ExternalProject (tests/fuzz/Fuzz.cmake) into build/fuzz, and ctest
# runs each target for a few seconds over its seeds in corpus/<target>/. Only the parsers' own
# sources are compiled here, instrumented with AddressSanitizer and UndefinedBehaviorSanitizer;
# no Vulkan, no GPU code, no store.
cmake_minimum_required(VERSION 3.25)
project(fusiond_fuzz LANGUAGES CXX)

if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "tests/fuzz needs clang++ (libFuzzer): configure with "
                      "-DCMAKE_CXX_COMPILER=clang++ (Debian packages clang, libclang-rt-14-dev)")
endif()
if(NOT CMAKE_BUILD_TYPE)
  # Debug: -g and assertions on; -O1 comes with the sanitizer flags below.
  set(CMAKE_BUILD_TYPE Debug CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

get_filename_component(FUSION_SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)

find_package(Threads REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(OpenMesh REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)

# Every finding stops the run: UBSan reports abort instead of printing and going on.
set(FUZZ_SANITIZE -fsanitize=address,undefined -fno-sanitize-recover=all
                  -fno-omit-frame-pointer)
add_compile_options(-O1 -g ${FUZZ_SANITIZE} -fsanitize=fuzzer-no-link -Wall -Wextra
                    -Wno-missing-field-initializers)
add_link_options(${FUZZ_SANITIZE})

set(S ${FUSION_SOURCE_DIR})
# The parsers, each library only what its sources need to link.
add_library(fz_mesh STATIC ${S}/mesh/io.cpp ${S}/mesh/ply.cpp ${S}/mesh/off.cpp ${S}/mesh/obj.cpp
                           ${S}/mesh/stl.cpp ${S}/mesh/glb.cpp)
target_include_directories(fz_mesh PUBLIC ${S})
target_link_libraries(fz_mesh PUBLIC nlohmann_json::nlohmann_json OpenMeshCore Eigen3::Eigen
                                     Threads::Threads)

add_library(fz_image STATIC ${S}/server/ingest/image.cpp)
target_include_directories(fz_image PUBLIC ${S})
target_link_libraries(fz_image PUBLIC PNG::PNG JPEG::JPEG Threads::Threads)

add_library(fz_kinect STATIC
  ${S}/server/ingest/kinect/stream.cpp ${S}/server/ingest/kinect/calibration.cpp
  ${S}/server/ingest/kinect/decode.cpp ${S}/server/ingest/kinect/kcap.cpp
  ${S}/server/ingest/kinect/metadata.cpp ${S}/server/ingest/kinect/kcap_source.cpp
  ${S}/server/ingest/kinect/camera.cpp)
target_include_directories(fz_kinect PUBLIC ${S})
target_link_libraries(fz_kinect PUBLIC nlohmann_json::nlohmann_json Threads::Threads)

# The request parsers: the scan spec, form fields and the frame stream.
add_library(fz_request STATIC ${S}/server/daemon/spec.cpp ${S}/server/pipeline/options.cpp
                              ${S}/server/http/request_parse.cpp ${S}/server/http/frame_stream.cpp)
target_include_directories(fz_request PUBLIC ${S})
target_link_libraries(fz_request PUBLIC nlohmann_json::nlohmann_json Eigen3::Eigen
                                        OpenMeshCore Threads::Threads)

function(fuzz_target name)
  add_executable(fuzz_${name} ${name}_fuzz.cpp)
  target_link_libraries(fuzz_${name} PRIVATE ${ARGN})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
endfunction()

fuzz_target(image fz_image)
fuzz_target(frame_stream fz_request fz_image)
fuzz_target(spec fz_request)
fuzz_target(mesh fz_mesh)
fuzz_target(kinect_packets fz_kinect)
fuzz_target(kcap fz_kinect)
