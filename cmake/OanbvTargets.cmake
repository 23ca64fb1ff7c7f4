# The single place that applies the project standard to every target.
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_program(OANBV_CCACHE ccache)
if(OANBV_CCACHE)
  set(CMAKE_C_COMPILER_LAUNCHER ${OANBV_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${OANBV_CCACHE})
  message(STATUS "oanbv: using ccache at ${OANBV_CCACHE}")
endif()

function(oanbv_apply_standard target)
  # GCC 12 reports false -Warray-bounds positives inside Eigen's SSE code paths
  # (instantiated from PCL and Eigen headers), so that one check is off.
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-array-bounds)
  if(OANBV_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  target_include_directories(${target} PUBLIC ${PROJECT_SOURCE_DIR})
endfunction()

# oanbv_library(NAME SOURCES... DEPS...) — one folder, one static library.
function(oanbv_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  if(NOT ARG_SOURCES)
    # A layer with no compiled code yet is a header-only interface target.
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} INTERFACE ${ARG_DEPS})
    return()
  endif()
  add_library(${name} STATIC ${ARG_SOURCES})
  oanbv_apply_standard(${name})
  target_link_libraries(${name} PUBLIC ${ARG_DEPS})
endfunction()

# oanbv_folder_library(NAME FOLDER [EXTRA_SOURCES...] DEPS...) — the .cc files of
# one folder (relative to the calling CMakeLists.txt) as one library.
function(oanbv_folder_library name folder)
  cmake_parse_arguments(ARG "" "" "EXTRA_SOURCES;DEPS" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cc)
  oanbv_library(${name} SOURCES ${sources} ${ARG_EXTRA_SOURCES} DEPS ${ARG_DEPS})
endfunction()

# oanbv_test(NAME SOURCES... DEPS...) — one GoogleTest executable, tests registered with CTest.
function(oanbv_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  oanbv_apply_standard(${name})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                       PROPERTIES TIMEOUT 300
                                  ENVIRONMENT "OANBV_TEST_OUTPUT=${CMAKE_BINARY_DIR}/test-output")
endfunction()

# oanbv_benchmark(NAME SOURCES... DEPS...) — a Google Benchmark program in build/bin.
function(oanbv_benchmark name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  oanbv_apply_standard(${name})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} benchmark::benchmark)
endfunction()
