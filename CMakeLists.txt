cmake_minimum_required(VERSION 3.22)
project(oanbv VERSION 0.1.0 LANGUAGES C CXX)

# One configure builds the libraries, the CLI, the tests and the benchmarks.
option(OANBV_BUILD_TESTS "Build GoogleTest unit tests" ON)
option(OANBV_BUILD_BENCHMARKS "Build Google Benchmark programs" ON)
option(OANBV_WERROR "Treat warnings as errors (CI turns this on)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake)
include(OanbvTargets)      # the one helper that applies standard, warnings, ccache
include(OanbvDependencies) # every find_package call lives here
include(OanbvLayers)       # the one-way dependencies, checked at configure time
include(OanbvSanitizers)   # OANBV_SANITIZE / OANBV_FUZZ (scripts/sanitize.sh, scripts/fuzz.sh)

# Libraries, bottom to top: core <- render <- datasets; core <- sessions; app on top.
# Inside core: geometry <- body <- perception <- planning <- baselines. Inside
# app: pipeline <- experiments, pipeline <- server, everything <- cli.
add_subdirectory(core)
add_subdirectory(render)
add_subdirectory(datasets)
add_subdirectory(sessions)
add_subdirectory(app)

include(Packaging)         # cmake --install and the .deb (cpack -G DEB)

if(OANBV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
