# server/cli: the `fusion` command.
add_executable(fusion cli/main.cpp cli/info.cpp cli/mesh_commands.cpp)
target_link_libraries(fusion PRIVATE fusion_vk fusion_mesh nlohmann_json::nlohmann_json)
# The binary lands at build/fusion, the path the README uses.
set_target_properties(fusion PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
