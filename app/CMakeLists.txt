# app: what a user runs, in layers (cmake/OanbvLayers.cmake checks them):
#   pipeline     the one plan path (capture + options -> plan run), the
#                operator loop's plan context and decisions, plan outputs
#   experiments  the paper's experiment drivers (bench, sweep, align)
#   server       the operator web server, split by concern
#   cli          the `oanbv` binary, one cmd_*.cc per subcommand
#   web          the operator page's assets (embedded into the server)
oanbv_folder_library(oanbv_pipeline pipeline
  DEPS oanbv_datasets oanbv_render oanbv_sessions oanbv_core opencv_objdetect)
# OANBV_VERSION and OANBV_GIT_COMMIT: `oanbv --version` and the code
# version shard records carry. The commit is read at configure time; a new
# commit (.git/logs/HEAD changes) re-runs the configure.
set(OANBV_GIT_COMMIT "")
find_program(OANBV_GIT git)
if(OANBV_GIT AND EXISTS ${PROJECT_SOURCE_DIR}/.git)
  execute_process(COMMAND ${OANBV_GIT} rev-parse --short=12 HEAD WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                  OUTPUT_VARIABLE OANBV_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(EXISTS ${PROJECT_SOURCE_DIR}/.git/logs/HEAD)
    set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/.git/logs/HEAD)
  endif()
endif()
target_compile_definitions(oanbv_pipeline PRIVATE OANBV_VERSION="${PROJECT_VERSION}"
                           OANBV_GIT_COMMIT="${OANBV_GIT_COMMIT}")

oanbv_folder_library(oanbv_experiments experiments DEPS oanbv_pipeline)

# The operator page (app/web/*) is embedded into the server at build time.
file(GLOB OANBV_WEB_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web/*)
set(OANBV_WEB_ASSETS_CC ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cc)
add_custom_command(
  OUTPUT ${OANBV_WEB_ASSETS_CC}
  COMMAND ${CMAKE_COMMAND} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/web -DOUT=${OANBV_WEB_ASSETS_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/server/embed_files.cmake
  DEPENDS ${OANBV_WEB_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/server/embed_files.cmake
  COMMENT "Embedding the operator page (app/web)"
  VERBATIM)
oanbv_folder_library(oanbv_server server EXTRA_SOURCES ${OANBV_WEB_ASSETS_CC}
  DEPS oanbv_pipeline PkgConfig::HTTPLIB)
# OANBV_SOURCE_DIR: where `oanbv serve` looks for node_modules/three when
# it is not next to the binary (docs/API.md, "Page assets").
target_compile_definitions(oanbv_server PRIVATE OANBV_VERSION="${PROJECT_VERSION}"
                           OANBV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The CLI. Subcommands register themselves with static objects, so the
# binary is built from the sources directly (not a static library, whose
# unreferenced objects the linker would drop).
file(GLOB OANBV_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cc)
add_executable(oanbv ${OANBV_CLI_SOURCES})
oanbv_apply_standard(oanbv)
target_link_libraries(oanbv PRIVATE oanbv_server oanbv_experiments oanbv_pipeline CLI11::CLI11)
