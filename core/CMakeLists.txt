# core: pure algorithms, one library per domain, bottom to top:
#   geometry <- body <- perception <- planning <- baselines
# Third-party libraries only; never render/datasets/sessions/app
# (cmake/OanbvLayers.cmake checks the includes at configure time).
oanbv_folder_library(oanbv_geometry geometry
  DEPS Eigen3::Eigen oanbv_pcl opencv_core nlohmann_json::nlohmann_json Threads::Threads)
oanbv_folder_library(oanbv_body body DEPS oanbv_geometry ZLIB::ZLIB)
oanbv_folder_library(oanbv_perception perception DEPS oanbv_body opencv_imgproc)
oanbv_folder_library(oanbv_planning planning DEPS oanbv_perception)
oanbv_folder_library(oanbv_baselines baselines DEPS oanbv_planning CGAL::CGAL ${OCTOMAP_LIBRARIES})
target_include_directories(oanbv_baselines SYSTEM PUBLIC ${OCTOMAP_INCLUDE_DIRS})

# All of core, for the layers above that use several domains.
add_library(oanbv_core INTERFACE)
target_link_libraries(oanbv_core INTERFACE oanbv_baselines)

# The evaluator's fast and reference scorers must round alike, so no fused
# multiply-add may be formed from a * b + c (docs/EVALUATOR.md). On x86-64
# without -march there is no FMA anyway; on aarch64 (SIMDe) there is.
file(GLOB OANBV_EVALUATOR_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/planning/evaluator*.cc)
set_source_files_properties(${OANBV_EVALUATOR_SOURCES} PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
