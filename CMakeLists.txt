cmake_minimum_required(VERSION 3.25)
project(fusiond VERSION 0.1.0 LANGUAGES CXX)

# Release unless told otherwise: lavapipe is slow enough without an unoptimised host side.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# -Wno-missing-field-initializers: the Vulkan idiom `VkFooInfo info{VK_STRUCTURE_TYPE_FOO}` zero-fills
# the rest on purpose.
add_compile_options(-Wall -Wextra -Wno-missing-field-initializers)

option(FUSION_BUILD_TESTS "Build the GoogleTest suite and the benchmarks" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(Dependencies)
include(Shaders)

# One layer per folder; arrows only point down (see DESIGN.md).
add_subdirectory(proto)
add_subdirectory(shaders)
add_subdirectory(gpu)
add_subdirectory(mesh)
add_subdirectory(server)

if(FUSION_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
