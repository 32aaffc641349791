# gpu/vk: the Vulkan compute runtime.
add_library(fusion_vk STATIC
  vk/error.cpp
  vk/context.cpp
  vk/buffer.cpp
  vk/kernel.cpp
  vk/sequence.cpp)
target_include_directories(fusion_vk PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fusion_vk PUBLIC Vulkan::Vulkan PRIVATE fusion_shaders)

# gpu/fusion: KinectFusion's kernels: depth preprocessing, the TSDF volume, marching cubes.
add_library(fusion_gpu_fusion STATIC
  fusion/preprocess.cpp
  fusion/volume.cpp
  fusion/tsdf_volume.cpp
  fusion/block_table.cpp
  fusion/hashed_volume.cpp
  fusion/hashed_volume_mesh.cpp
  fusion/marching_cubes_table.cpp
  fusion/tracker.cpp)
target_link_libraries(fusion_gpu_fusion PUBLIC fusion_vk fusion_proto PRIVATE Eigen3::Eigen)

# gpu/fit: per-vertex quadric surface fitting over host-built CSR neighbourhoods.
add_library(fusion_gpu_fit STATIC fit/surface_fitter.cpp)
target_link_libraries(fusion_gpu_fit PUBLIC fusion_vk)
