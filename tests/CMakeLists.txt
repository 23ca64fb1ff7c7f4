# One test executable per layer; files are picked up by glob so each layer's
# tests live in tests/<layer>/*_test.cc.
set(OANBV_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR})
# Each layer's tests link the layers they use; the tests that drive the CLI
# binary (app, render, datasets) depend on it. A sanitizer build
# (scripts/sanitize.sh) then compiles only what its test subset needs.
set(OANBV_TEST_DEPS_core oanbv_datasets oanbv_core)
set(OANBV_TEST_DEPS_render oanbv_datasets oanbv_render oanbv_core)
set(OANBV_TEST_DEPS_datasets oanbv_datasets oanbv_render oanbv_core)
set(OANBV_TEST_DEPS_sessions oanbv_sessions oanbv_core)
set(OANBV_TEST_DEPS_app oanbv_experiments oanbv_pipeline oanbv_datasets oanbv_render oanbv_sessions
    oanbv_core)
# node runs the browser tests and writes the bag test fixtures (tests/bag/).
find_program(OANBV_NODE node)
foreach(layer core render datasets sessions app)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*_test.cc)
  if(sources)
    oanbv_test(oanbv_${layer}_tests SOURCES ${sources} ${CMAKE_CURRENT_SOURCE_DIR}/test_util.cc
               DEPS ${OANBV_TEST_DEPS_${layer}})
    target_compile_definitions(oanbv_${layer}_tests PRIVATE
      OANBV_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
      OANBV_BINARY_DIR="${CMAKE_BINARY_DIR}"
      OANBV_CLI="$<TARGET_FILE:oanbv>" OANBV_NODE="${OANBV_NODE}")
    if(layer STREQUAL "app" OR NOT OANBV_SANITIZE)
      add_dependencies(oanbv_${layer}_tests oanbv)
    endif()
  endif()
endforeach()

# The server API tests talk HTTP to a real `oanbv serve` on loopback.
if(TARGET oanbv_app_tests)
  target_link_libraries(oanbv_app_tests PRIVATE PkgConfig::HTTPLIB)
endif()

# Browser end-to-end test of the operator page: Playwright (playwright-core
# from npm) driving Debian's Chromium. When /usr/bin/chromium or
# node_modules/playwright-core is missing it fails under CI (CI=true) and
# prints SKIPPED (a skip, not a pass) elsewhere.
if(OANBV_NODE)
  add_test(NAME browser_e2e
           COMMAND ${OANBV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/e2e.mjs --only e2e
                   --oanbv $<TARGET_FILE:oanbv> --out ${CMAKE_BINARY_DIR}/test-output/browser)
  set_tests_properties(browser_e2e PROPERTIES TIMEOUT 300 SKIP_REGULAR_EXPRESSION "SKIPPED")
  # The operator page's issue #24 suite (tests/browser/operator.mjs), with
  # its speed measurements: alone, so other tests do not load the cores.
  add_test(NAME browser_operator
           COMMAND ${OANBV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/e2e.mjs --only operator
                   --oanbv $<TARGET_FILE:oanbv> --out ${CMAKE_BINARY_DIR}/test-output/browser)
  set_tests_properties(browser_operator PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE
                       SKIP_REGULAR_EXPRESSION "SKIPPED")
  # A capture without a mesh estimate: the template fit's hypotheses on the
  # page, the person marked with a box, re-planned, approved (tests/browser/template_fit.mjs).
  add_test(NAME browser_template_fit
           COMMAND ${OANBV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/e2e.mjs --only template_fit
                   --oanbv $<TARGET_FILE:oanbv> --out ${CMAKE_BINARY_DIR}/test-output/browser)
  set_tests_properties(browser_template_fit PROPERTIES TIMEOUT 300 SKIP_REGULAR_EXPRESSION "SKIPPED")
endif()

# libFuzzer targets of the readers (cmake/OanbvSanitizers.cmake, scripts/fuzz.sh).
if(OANBV_FUZZ)
  add_subdirectory(fuzz)
endif()

# A small bench through a real single-node Slurm cluster (job array +
# dependent merge) equals the same bench in one process. Needs root and
# Debian's slurmctld, slurmd, slurm-client and munge (scripts/setup.sh);
# fails under CI without them.
add_test(NAME slurm_bench
         COMMAND ${PROJECT_SOURCE_DIR}/tests/slurm/slurm_bench_test.sh $<TARGET_FILE:oanbv>
                 ${CMAKE_BINARY_DIR}/test-output/slurm)
set_tests_properties(slurm_bench PROPERTIES TIMEOUT 900 RUN_SERIAL TRUE SKIP_REGULAR_EXPRESSION "SKIPPED")

# The tree is formatted by .clang-format (scripts/check-format.sh --fix formats it).
add_test(NAME clang_format COMMAND ${PROJECT_SOURCE_DIR}/scripts/check-format.sh)

if(OANBV_BUILD_BENCHMARKS)
  file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*_bench.cc)
  foreach(src ${bench_sources})
    get_filename_component(name ${src} NAME_WE)
    oanbv_benchmark(oanbv_${name} SOURCES ${src}
                    DEPS oanbv_experiments oanbv_pipeline oanbv_datasets oanbv_render oanbv_sessions
                         oanbv_core)
  endforeach()
endif()

# The Debian package end to end (scripts/test-package.sh): cpack builds the
# .deb, dpkg-deb unpacks it into an empty prefix, and from there, with the
# source tree hidden where a mount namespace allows, `plan` and `serve` run
# and the page draws its 3D view. Without cpack, dpkg-deb, dpkg-shlibdeps
# or curl it fails under CI and prints SKIPPED elsewhere.
add_test(NAME package_deb
         COMMAND ${PROJECT_SOURCE_DIR}/scripts/test-package.sh ${CMAKE_BINARY_DIR}
                 ${CMAKE_BINARY_DIR}/test-output/package)
set_tests_properties(package_deb PROPERTIES TIMEOUT 300 LABELS package
                     ENVIRONMENT "CPACK=${CMAKE_CPACK_COMMAND}" SKIP_REGULAR_EXPRESSION "SKIPPED")
