# core: geometry, camera, clouds, body model, perception, planning, metrics.
# Depends on third-party libraries only; never on render/datasets/sessions/app.
file(GLOB OANBV_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
oanbv_library(oanbv_core
  SOURCES ${OANBV_CORE_SOURCES}
  DEPS Eigen3::Eigen oanbv_pcl opencv_core opencv_imgproc nlohmann_json::nlohmann_json
       CGAL::CGAL ${OCTOMAP_LIBRARIES} ZLIB::ZLIB Threads::Threads)
target_include_directories(oanbv_core SYSTEM PUBLIC ${OCTOMAP_INCLUDE_DIRS})

# The evaluator's fast and reference scorers must round alike, so no fused
# multiply-add may be formed from a * b + c (docs/EVALUATOR.md). On x86-64
# without -march there is no FMA anyway; on aarch64 (SIMDe) there is.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/evaluator.cc
                            PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
