include(GoogleTest)

fusion_add_shader_library(fusion_test_shaders
  NAMESPACE fusion::test_shaders
  SOURCES shaders/fill_pattern.comp shaders/add_one.comp shaders/sum_pair.comp
          shaders/group_index.comp
  INCLUDE_DIRS ${PROJECT_SOURCE_DIR}/shaders)

# CPU references of the GPU kernels: the tests' oracle and the benchmarks' baseline.
add_library(fusion_reference STATIC reference/preprocess_ref.cpp reference/fusion_ref.cpp)
target_link_libraries(fusion_reference PUBLIC fusion_gpu_fusion)

add_library(fusion_test_support STATIC support/gpu_test.cpp)
target_link_libraries(fusion_test_support PUBLIC fusion_vk fusion_test_shaders GTest::gtest Threads::Threads)

# Synthetic RGB-D scenes (analytic SDFs, Kinect noise model, trajectories).
add_library(fusion_synthetic STATIC support/synthetic.cpp)
target_link_libraries(fusion_synthetic PUBLIC fusion_mesh fusion_proto Threads::Threads)

add_executable(synthetic_tests support/synthetic_test.cpp)
target_link_libraries(synthetic_tests PRIVATE fusion_synthetic GTest::gtest_main)
gtest_discover_tests(synthetic_tests DISCOVERY_MODE PRE_TEST)

add_executable(gpu_tests gpu/vk_runtime_test.cpp gpu/preprocess_test.cpp gpu/tsdf_test.cpp
                         gpu/fusion_test.cpp gpu/icp_test.cpp gpu/pipeline_test.cpp
                         gpu/fit_test.cpp gpu/hashed_volume_test.cpp)
target_link_libraries(gpu_tests PRIVATE fusion_test_support fusion_reference fusion_shaders fusion_mesh
                                        fusion_synthetic fusion_pipeline fusion_mesh_gpu
                                        GTest::gtest_main)
# Every GPU test runs with the Khronos validation layer and synchronization validation on.
gtest_discover_tests(gpu_tests
  PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
  DISCOVERY_MODE PRE_TEST)

add_test(NAME cli.info COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/info.sh $<TARGET_FILE:fusion>)
# proto/openapi.yaml documents every option range the code checks, as the code checks it.
add_test(NAME cli.openapi_ranges
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/openapi_ranges.py
                 $<TARGET_FILE:fusion> ${PROJECT_SOURCE_DIR}/proto/openapi.yaml)
add_test(NAME cli.no_driver COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/no_driver.sh $<TARGET_FILE:fusion>)

add_subdirectory(bench)

add_executable(mesh_tests mesh/io_test.cpp mesh/io_dialects_test.cpp mesh/check_test.cpp
                          mesh/metrics_test.cpp mesh/equalize_test.cpp mesh/subdivide_test.cpp
                          mesh/fit_test.cpp mesh/repair_test.cpp mesh/fit_converge_test.cpp
                          mesh/fit_robust_test.cpp
                          mesh/equalize_flat_test.cpp)
target_link_libraries(mesh_tests PRIVATE fusion_mesh GTest::gtest_main)
gtest_discover_tests(mesh_tests DISCOVERY_MODE PRE_TEST)
add_test(NAME cli.mesh COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/mesh_cli.sh $<TARGET_FILE:fusion>)
add_test(NAME cli.enhance COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/enhance_cli.sh $<TARGET_FILE:fusion>)
add_test(NAME cli.reconstruct
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/reconstruct.sh $<TARGET_FILE:fusion>)

add_executable(ingest_tests ingest/image_test.cpp ingest/readers_test.cpp ingest/test_jpeg.cpp)
target_link_libraries(ingest_tests PRIVATE fusion_ingest PNG::PNG JPEG::JPEG GTest::gtest_main)
gtest_discover_tests(ingest_tests DISCOVERY_MODE PRE_TEST)

add_executable(pipeline_tests pipeline/enhance_test.cpp)
target_link_libraries(pipeline_tests PRIVATE fusion_pipeline GTest::gtest_main)
gtest_discover_tests(pipeline_tests DISCOVERY_MODE PRE_TEST)

# Kinect v1: the driver above USB, through synthesized packets and captures; the end-to-end
# reconstruction of a synthetic capture runs on the GPU with validation like the GPU tests.
add_library(fusion_kinect_synth STATIC support/kinect_synth.cpp)
target_link_libraries(fusion_kinect_synth PUBLIC fusion_kinect)
add_executable(kinect_tests ingest/kinect_test.cpp ingest/kinect_e2e_test.cpp)
target_link_libraries(kinect_tests PRIVATE fusion_kinect_synth fusion_synthetic fusion_pipeline
                                           fusion_test_support GTest::gtest_main)
gtest_discover_tests(kinect_tests PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
                     DISCOVERY_MODE PRE_TEST)
add_executable(kinect_synth ingest/kinect_synth_main.cpp)
target_link_libraries(kinect_synth PRIVATE fusion_kinect_synth fusion_synthetic)
add_test(NAME cli.kinect COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/kinect_cli.sh $<TARGET_FILE:fusion>
                                 $<TARGET_FILE:kinect_synth>)

# fusiond: the store (no GPU), the API as plain functions, and the service over loopback HTTP.
add_executable(server_tests server/store_test.cpp server/recovery_test.cpp server/api_test.cpp
                            server/errors_test.cpp server/full_disk_test.cpp
                            server/openapi_test.cpp server/option_names_test.cpp)
target_link_libraries(server_tests PRIVATE fusion_service fusion_synthetic GTest::gtest_main)
target_compile_definitions(server_tests PRIVATE FUSION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(server_tests DISCOVERY_MODE PRE_TEST)

# The record stores' contract on SQLite and on PostgreSQL (a throwaway cluster per process),
# and the blob store's on a directory and on S3 (s3rver), with the S3 backend's own checks.
add_executable(store_tests server/record_store_test.cpp server/blob_store_test.cpp
                           server/s3_blob_test.cpp server/s3_batch_test.cpp
                           server/s3_credentials_test.cpp)
# cpp-httplib: the S3 fake of s3_batch_test.cpp, the credential endpoints of
# s3_credentials_test.cpp.
target_link_libraries(store_tests PRIVATE fusion_store PkgConfig::LIBPQ PkgConfig::HTTPLIB
                                          Threads::Threads GTest::gtest_main)
# s3rver, the S3-protocol server of the S3 blob store's tests (npm ci --prefix tests/s3).
set(FUSION_S3RVER "${CMAKE_CURRENT_SOURCE_DIR}/s3/node_modules/s3rver/bin/s3rver.js")
target_compile_definitions(store_tests PRIVATE FUSION_S3RVER="${FUSION_S3RVER}")
gtest_discover_tests(store_tests DISCOVERY_MODE PRE_TEST)

# One api and two worker fusiond processes on one PostgreSQL and one blob directory.
add_executable(multinode_tests server/multinode_test.cpp)
target_link_libraries(multinode_tests PRIVATE fusion_synthetic fusion_pipeline PkgConfig::LIBPQ
                                              PkgConfig::HTTPLIB GTest::gtest_main)
target_compile_definitions(multinode_tests PRIVATE FUSIOND_BINARY="$<TARGET_FILE:fusiond>")
add_dependencies(multinode_tests fusiond)
gtest_discover_tests(multinode_tests DISCOVERY_MODE PRE_TEST PROPERTIES TIMEOUT 400)

# fusiond --role api opens no Vulkan device and still serves uploads.
add_executable(role_tests server/role_test.cpp)
target_link_libraries(role_tests PRIVATE fusion_synthetic fusion_pipeline PkgConfig::HTTPLIB
                                         GTest::gtest_main)
target_compile_definitions(role_tests PRIVATE FUSIOND_BINARY="$<TARGET_FILE:fusiond>")
add_dependencies(role_tests fusiond)
gtest_discover_tests(role_tests DISCOVERY_MODE PRE_TEST PROPERTIES TIMEOUT 120)

# fusiond with --blobs s3:// on s3rver: a scan end to end, and an S3 outage answered with 503.
add_executable(s3_node_tests server/s3_node_test.cpp)
target_link_libraries(s3_node_tests PRIVATE fusion_synthetic fusion_pipeline fusion_store
                                            PkgConfig::HTTPLIB GTest::gtest_main)
target_compile_definitions(s3_node_tests PRIVATE FUSIOND_BINARY="$<TARGET_FILE:fusiond>"
                                                 FUSION_S3RVER="${FUSION_S3RVER}")
add_dependencies(s3_node_tests fusiond)
gtest_discover_tests(s3_node_tests DISCOVERY_MODE PRE_TEST PROPERTIES TIMEOUT 400)

# Downloads streamed from the blob store, on a directory and on S3 (s3rver): no GPU.
add_executable(download_tests server/download_test.cpp)
target_link_libraries(download_tests PRIVATE fusion_http GTest::gtest_main)
target_compile_definitions(download_tests PRIVATE FUSION_S3RVER="${FUSION_S3RVER}")
gtest_discover_tests(download_tests DISCOVERY_MODE PRE_TEST)

add_executable(http_tests server/http_test.cpp server/hardening_test.cpp)
target_link_libraries(http_tests PRIVATE fusion_http fusion_test_support fusion_synthetic
                                         GTest::gtest_main)
target_compile_definitions(http_tests PRIVATE FUSIOND_BINARY="$<TARGET_FILE:fusiond>")
add_dependencies(http_tests fusiond)
gtest_discover_tests(http_tests
  PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
  DISCOVERY_MODE PRE_TEST)
add_executable(stream_tests server/stream_test.cpp)
target_link_libraries(stream_tests PRIVATE fusion_http fusion_test_support fusion_synthetic
                                           GTest::gtest_main)
target_compile_definitions(stream_tests PRIVATE FUSION_BINARY="$<TARGET_FILE:fusion>")
add_dependencies(stream_tests fusion)
gtest_discover_tests(stream_tests
  PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
  DISCOVERY_MODE PRE_TEST)
add_test(NAME cli.fusiond COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/fusiond_cli.sh $<TARGET_FILE:fusiond>)

# The dashboard: static files, and the page in headless Chromium against a loopback fusiond.
add_executable(dashboard_tests server/dashboard_test.cpp)
target_link_libraries(dashboard_tests PRIVATE fusion_http fusion_test_support fusion_synthetic
                                              GTest::gtest_main)
target_compile_definitions(dashboard_tests PRIVATE FUSION_WEB_DIR="${PROJECT_SOURCE_DIR}/server/web"
                                                   FUSION_TEST_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
gtest_discover_tests(dashboard_tests PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
                     DISCOVERY_MODE PRE_TEST)

# Live fusion of open scans: fused before finish, previews, restart, cancel, several at once.
add_executable(live_fusion_tests server/live_fusion_test.cpp)
target_link_libraries(live_fusion_tests PRIVATE fusion_http fusion_test_support fusion_synthetic
                                                GTest::gtest_main)
gtest_discover_tests(live_fusion_tests PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
                     DISCOVERY_MODE PRE_TEST)

# Live Kinect scans through the API, a replayed synthetic capture standing in for the camera.
add_executable(live_scan_tests server/live_scan_test.cpp)
target_link_libraries(live_scan_tests PRIVATE fusion_http fusion_test_support fusion_synthetic
                                              fusion_kinect_synth GTest::gtest_main)
gtest_discover_tests(live_scan_tests PROPERTIES ENVIRONMENT "FUSION_VK_VALIDATION=1"
                     DISCOVERY_MODE PRE_TEST)

# libFuzzer targets for every parser of outside bytes, built with clang when it is there.
include(fuzz/Fuzz.cmake)
