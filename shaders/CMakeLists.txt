file(GLOB shader_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.comp)
fusion_add_shader_library(fusion_shaders
  NAMESPACE fusion::shaders
  SOURCES ${shader_sources}
  INCLUDE_DIRS ${CMAKE_CURRENT_SOURCE_DIR})
