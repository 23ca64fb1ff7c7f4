# datasets: capture format v1, importers, the procedural simulator, scenarios.
file(GLOB OANBV_DATASETS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
oanbv_library(oanbv_datasets
  SOURCES ${OANBV_DATASETS_SOURCES}
  DEPS oanbv_core oanbv_render opencv_imgcodecs assimp::assimp ZLIB::ZLIB)
