# datasets: capture format v1, importers (ROS 2 bags in bag/), the procedural simulator, scenarios.
file(GLOB OANBV_DATASETS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc
     ${CMAKE_CURRENT_SOURCE_DIR}/bag/*.cc)
oanbv_library(oanbv_datasets
  SOURCES ${OANBV_DATASETS_SOURCES}
  DEPS oanbv_core oanbv_render opencv_imgcodecs assimp::assimp ZLIB::ZLIB SQLite::SQLite3
       PkgConfig::ZSTD PkgConfig::LZ4 PkgConfig::YAML)
