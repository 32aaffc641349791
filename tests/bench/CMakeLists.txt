# Benchmarks print JSON lines; they are built with the tests but never part of the verdict.
add_executable(bench_preprocess preprocess.cpp)
target_link_libraries(bench_preprocess PRIVATE fusion_reference nlohmann_json::nlohmann_json)
set_target_properties(bench_preprocess PROPERTIES RUNTIME_OUTPUT_DIRECTORY
                                                  ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_mesh_io mesh_io.cpp)
target_link_libraries(bench_mesh_io PRIVATE fusion_mesh nlohmann_json::nlohmann_json)
target_compile_definitions(bench_mesh_io PRIVATE FUSION_BENCH_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
set_target_properties(bench_mesh_io PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_fusion fusion.cpp)
target_link_libraries(bench_fusion PRIVATE fusion_pipeline nlohmann_json::nlohmann_json)
target_compile_definitions(bench_fusion PRIVATE FUSION_BENCH_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
set_target_properties(bench_fusion PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_reconstruct reconstruct.cpp)
target_link_libraries(bench_reconstruct PRIVATE fusion_pipeline nlohmann_json::nlohmann_json)
target_compile_definitions(bench_reconstruct PRIVATE FUSION_BENCH_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
set_target_properties(bench_reconstruct PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_enhance enhance.cpp)
target_link_libraries(bench_enhance PRIVATE fusion_mesh nlohmann_json::nlohmann_json)
set_target_properties(bench_enhance PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_fit fit.cpp)
target_link_libraries(bench_fit PRIVATE fusion_mesh_gpu nlohmann_json::nlohmann_json)
target_compile_definitions(bench_fit PRIVATE FUSION_BENCH_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
set_target_properties(bench_fit PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_quality quality.cpp)
target_link_libraries(bench_quality PRIVATE fusion_mesh nlohmann_json::nlohmann_json)
target_compile_definitions(bench_quality PRIVATE FUSION_BENCH_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
set_target_properties(bench_quality PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_kinect kinect.cpp)
target_link_libraries(bench_kinect PRIVATE fusion_kinect_synth fusion_synthetic fusion_service
                                           PNG::PNG nlohmann_json::nlohmann_json)
target_compile_definitions(bench_kinect PRIVATE FUSION_BENCH_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
set_target_properties(bench_kinect PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_live live.cpp)
target_link_libraries(bench_live PRIVATE fusion_http nlohmann_json::nlohmann_json)
target_compile_definitions(bench_live PRIVATE FUSION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(bench_live PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_ingest ingest.cpp ${PROJECT_SOURCE_DIR}/tests/ingest/test_jpeg.cpp)
target_link_libraries(bench_ingest PRIVATE fusion_http fusion_synthetic JPEG::JPEG GTest::gtest
                                           nlohmann_json::nlohmann_json)
set_target_properties(bench_ingest PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_queue queue.cpp)
target_link_libraries(bench_queue PRIVATE fusion_store PkgConfig::LIBPQ Threads::Threads)
set_target_properties(bench_queue PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)

add_executable(bench_blobs blobs.cpp)
target_link_libraries(bench_blobs PRIVATE fusion_store nlohmann_json::nlohmann_json Threads::Threads)
target_compile_definitions(bench_blobs PRIVATE
  FUSION_S3RVER="${PROJECT_SOURCE_DIR}/tests/s3/node_modules/s3rver/bin/s3rver.js")
set_target_properties(bench_blobs PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
