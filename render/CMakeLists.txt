# render: offscreen OpenGL (OSMesa) renders, overlays, previews, contact sheets.
file(GLOB OANBV_RENDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
oanbv_library(oanbv_render
  SOURCES ${OANBV_RENDER_SOURCES}
  DEPS oanbv_core PkgConfig::OSMESA opencv_imgcodecs)
