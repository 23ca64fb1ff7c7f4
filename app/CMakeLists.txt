# app: the `oanbv` CLI. Each cmd_*.cc parses one subcommand's flags into
# Options and calls the libraries.
file(GLOB OANBV_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)

# The operator page (app/web/*) is embedded into the binary at build time.
file(GLOB OANBV_WEB_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web/*)
set(OANBV_WEB_ASSETS_CC ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cc)
add_custom_command(
  OUTPUT ${OANBV_WEB_ASSETS_CC}
  COMMAND ${CMAKE_COMMAND} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/web -DOUT=${OANBV_WEB_ASSETS_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_files.cmake
  DEPENDS ${OANBV_WEB_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/embed_files.cmake
  COMMENT "Embedding the operator page (app/web)"
  VERBATIM)

add_executable(oanbv ${OANBV_APP_SOURCES} ${OANBV_WEB_ASSETS_CC})
oanbv_apply_standard(oanbv)
target_link_libraries(oanbv PRIVATE oanbv_datasets oanbv_render oanbv_sessions oanbv_core
                      CLI11::CLI11 PkgConfig::HTTPLIB)
# OANBV_SOURCE_DIR: where `oanbv serve` looks for node_modules/three when
# it is not next to the binary (docs/API.md, "Page assets").
target_compile_definitions(oanbv PRIVATE OANBV_VERSION="${PROJECT_VERSION}"
                           OANBV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
