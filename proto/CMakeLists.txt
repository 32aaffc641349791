# The contract: header-only, depends on nothing of ours.
add_library(fusion_proto INTERFACE)
target_include_directories(fusion_proto INTERFACE ${PROJECT_SOURCE_DIR})
