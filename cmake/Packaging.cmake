# What `cmake --install` puts under the prefix, and the Debian package CPack
# makes of it (`cpack -G DEB`, scripts/package.sh; tested by
# scripts/test-package.sh, the `package_deb` CTest test):
#
#   bin/oanbv                                  the CLI (the operator page is embedded in it)
#   share/oanbv/node_modules/three/...         the three.js files the page imports, its LICENSE
#                                              (found by app/server/assets.cc FindVendorDir)
#   share/man/man1/oanbv.1.gz                  the man page (docs/oanbv.1)
#   share/doc/oanbv/README.md, docs/*.md       the documentation
#
# Installing does not build: build the `oanbv` target first (scripts/package.sh
# does), so that packaging never waits for the tests and benchmarks that
# `all` also builds.
include(GNUInstallDirs)
set(CMAKE_SKIP_INSTALL_ALL_DEPENDENCY TRUE)

install(TARGETS oanbv RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# three.js: only the modules the page's import map names (app/web/index.html:
# three and OrbitControls, which imports only three), from the npm package in
# the source tree. Without it the installed page has no 3D view.
set(OANBV_THREE_DIR ${PROJECT_SOURCE_DIR}/node_modules/three
    CACHE PATH "The three.js npm package installed with the binary")
set(OANBV_THREE_FILES build/three.module.js examples/jsm/controls/OrbitControls.js)
set(OANBV_THREE_DEST ${CMAKE_INSTALL_DATADIR}/oanbv/node_modules/three)
if(EXISTS ${OANBV_THREE_DIR}/build/three.module.js)
  foreach(f IN LISTS OANBV_THREE_FILES)
    get_filename_component(sub ${f} DIRECTORY)
    install(FILES ${OANBV_THREE_DIR}/${f} DESTINATION ${OANBV_THREE_DEST}/${sub})
  endforeach()
  # MIT licence: its text goes with the copy.
  install(FILES ${OANBV_THREE_DIR}/LICENSE ${OANBV_THREE_DIR}/package.json
          DESTINATION ${OANBV_THREE_DEST})
else()
  message(STATUS "oanbv: no three.js at ${OANBV_THREE_DIR} (npm install): "
                 "the installed operator page will have no 3D view")
endif()

# The man page, gzipped as Debian installs man pages.
set(OANBV_MAN_PAGE ${PROJECT_SOURCE_DIR}/docs/oanbv.1)
install(CODE "
  set(dir \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_MANDIR}/man1\")
  file(MAKE_DIRECTORY \"\${dir}\")
  message(STATUS \"Installing: \${dir}/oanbv.1.gz\")
  file(ARCHIVE_CREATE OUTPUT \"\${dir}/oanbv.1.gz\" PATHS \"${OANBV_MAN_PAGE}\"
       FORMAT raw COMPRESSION GZip)
  list(APPEND CMAKE_INSTALL_MANIFEST_FILES \"\${dir}/oanbv.1.gz\")")

# The documentation, laid out as in the source tree so that the README's
# links (docs/API.md, ...) hold.
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
file(GLOB OANBV_DOCS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/docs/*.md)
install(FILES ${OANBV_DOCS} DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs)

# The Debian package. Its Depends line is what dpkg-shlibdeps (dpkg-dev)
# finds for the binary's shared libraries: Debian package names with their
# minimum versions.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME oanbv)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_VENDOR "OA-NBV Operator")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
    "occlusion-aware next-best-view planning for robots that find people")
set(CPACK_PACKAGE_DESCRIPTION
    "The oanbv command plans where a legged robot should look from next to see\n"
    "a partially occluded person (OA-NBV), renders the proposed views, and\n"
    "serves an operator web page to approve or override the choice before the\n"
    "robot moves. It also runs the method's simulation experiments.")
string(REPLACE ";" "" CPACK_PACKAGE_DESCRIPTION "${CPACK_PACKAGE_DESCRIPTION}")
set(CPACK_PACKAGE_CONTACT "OA-NBV Operator maintainers")
set(CPACK_DEBIAN_PACKAGE_MAINTAINER "OA-NBV Operator maintainers")
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # oanbv_VERSION_ARCH.deb
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# OANBV_GL=egl loads libEGL.so.1 at run time (render/gl_context.cc).
set(CPACK_DEBIAN_PACKAGE_SUGGESTS libegl1)
set(CPACK_STRIP_FILES TRUE)
set(CPACK_DEBIAN_COMPRESSION_TYPE xz)
include(CPack)
