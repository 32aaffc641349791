# server/ingest: dataset readers and image codecs.
add_library(fusion_ingest STATIC
  ingest/image.cpp
  ingest/image_encode.cpp
  ingest/tum.cpp
  ingest/seven_scenes.cpp
  ingest/open_dataset.cpp)
target_include_directories(fusion_ingest PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fusion_ingest PUBLIC fusion_proto fusion_kinect PRIVATE PNG::PNG JPEG::JPEG)

# server/ingest/kinect: Kinect v1 over libusb, the .kcap capture format and its FrameSource.
add_library(fusion_kinect STATIC
  ingest/kinect/stream.cpp ingest/kinect/calibration.cpp ingest/kinect/decode.cpp
  ingest/kinect/kcap.cpp ingest/kinect/metadata.cpp ingest/kinect/kcap_source.cpp
  ingest/kinect/camera.cpp ingest/kinect/replay_transport.cpp ingest/kinect/libusb_transport.cpp)
target_include_directories(fusion_kinect PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fusion_kinect PUBLIC fusion_proto nlohmann_json::nlohmann_json
                                           Threads::Threads PRIVATE PkgConfig::LIBUSB)

# server/pipeline: a reconstruction job, frames -> gpu/fusion -> mesh -> files.
add_library(fusion_pipeline STATIC pipeline/options.cpp pipeline/reconstruct.cpp pipeline/fusion.cpp pipeline/trajectory.cpp
                                   pipeline/enhance.cpp)
target_link_libraries(fusion_pipeline PRIVATE Eigen3::Eigen PUBLIC fusion_gpu_fusion fusion_mesh fusion_mesh_gpu fusion_ingest
                                             nlohmann_json::nlohmann_json)

# server/cli: the `fusion` command.
add_executable(fusion cli/main.cpp cli/args.cpp cli/info.cpp cli/mesh_commands.cpp
                      cli/reconstruct_command.cpp cli/enhance_command.cpp cli/kinect_commands.cpp
                      cli/upload_command.cpp)
target_link_libraries(fusion PRIVATE fusion_vk fusion_mesh fusion_pipeline
                                     nlohmann_json::nlohmann_json PkgConfig::HTTPLIB)
# The binary lands at build/fusion, the path the README uses.
set_target_properties(fusion PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

# server/store, server/daemon, server/http: the fusiond service (store -> jobs -> API -> sockets).
add_library(fusion_store STATIC store/files.cpp store/store.cpp store/recovery.cpp
                                store/reimport.cpp
                                store/dir_blobs.cpp store/sqlite_records.cpp
                                store/postgres_records.cpp store/s3_sign.cpp
                                store/s3_client.cpp store/s3_blobs.cpp
                                store/s3_credentials.cpp)
target_include_directories(fusion_store PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fusion_store PUBLIC fusion_proto nlohmann_json::nlohmann_json
                                   PRIVATE SQLite::SQLite3 PkgConfig::LIBPQ
                                           CURL::libcurl OpenSSL::Crypto)
add_library(fusion_service STATIC daemon/spec.cpp
                                  daemon/jobs.cpp daemon/live_fusion.cpp daemon/metrics.cpp daemon/live_scans.cpp http/api.cpp
                                  http/api_records.cpp http/api_util.cpp http/errors.cpp
                                  http/stream.cpp http/frame_stream.cpp http/request_parse.cpp http/auth.cpp http/static_files.cpp)
target_link_libraries(fusion_service PUBLIC fusion_store fusion_pipeline fusion_ingest fusion_mesh
                                            nlohmann_json::nlohmann_json)
add_library(fusion_http STATIC http/server.cpp http/connection.cpp)
target_link_libraries(fusion_http PUBLIC fusion_service PkgConfig::HTTPLIB)

add_executable(fusiond fusiond.cpp)
target_link_libraries(fusiond PRIVATE fusion_http fusion_vk Threads::Threads)
target_compile_definitions(fusiond PRIVATE FUSIOND_WEB_DIR="${CMAKE_CURRENT_SOURCE_DIR}/web")
set_target_properties(fusiond PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
