# mesh/: the mesh model, io, checks and repair, metrics, butterfly subdivision.
add_library(fusion_mesh STATIC
  io.cpp ply.cpp off.cpp obj.cpp stl.cpp glb.cpp
  check.cpp repair.cpp model.cpp metrics.cpp equalize.cpp subdivide.cpp fit.cpp)
target_include_directories(fusion_mesh PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fusion_mesh PUBLIC fusion_proto nlohmann_json::nlohmann_json
                                         OpenMeshCore Eigen3::Eigen Threads::Threads)
