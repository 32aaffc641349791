# mesh/: the mesh model, io, checks and repair, metrics, butterfly subdivision.
add_library(fusion_mesh STATIC
  io.cpp ply.cpp off.cpp obj.cpp stl.cpp glb.cpp
  check.cpp repair.cpp model.cpp metrics.cpp equalize.cpp subdivide.cpp fit.cpp
  fit_loop.cpp fit_normals.cpp)
target_include_directories(fusion_mesh PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fusion_mesh PUBLIC fusion_proto nlohmann_json::nlohmann_json
                                         OpenMeshCore Eigen3::Eigen Threads::Threads)

# Surface fitting's GPU backend: mesh/fit over gpu/fit (kept apart so fusion_mesh needs no Vulkan).
add_library(fusion_mesh_gpu STATIC fit_gpu.cpp)
target_link_libraries(fusion_mesh_gpu PUBLIC fusion_mesh fusion_gpu_fit)
