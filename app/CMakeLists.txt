# app: the `oanbv` CLI. Each cmd_*.cc parses one subcommand's flags into
# Options and calls the libraries.
file(GLOB OANBV_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_executable(oanbv ${OANBV_APP_SOURCES})
oanbv_apply_standard(oanbv)
target_link_libraries(oanbv PRIVATE oanbv_datasets oanbv_render oanbv_sessions oanbv_core
                      CLI11::CLI11 PkgConfig::HTTPLIB)
target_compile_definitions(oanbv PRIVATE OANBV_VERSION="${PROJECT_VERSION}")
