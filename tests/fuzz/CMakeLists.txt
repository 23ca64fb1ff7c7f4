# libFuzzer targets of the readers (OANBV_FUZZ=ON, clang): scripts/fuzz.sh
# builds and runs them; docs/TESTING.md records what ran and what it found.
# The libraries are instrumented with -fsanitize=fuzzer-no-link (plus the
# sanitizers) by cmake/OanbvSanitizers.cmake; only these executables link
# libFuzzer's main.
add_custom_target(oanbv_fuzzers)
set(OANBV_FUZZ_TARGETS capture cloud npz mesh plan_json operator_json bag)
foreach(name ${OANBV_FUZZ_TARGETS})
  add_executable(oanbv_fuzz_${name} fuzz_${name}.cc)
  oanbv_apply_standard(oanbv_fuzz_${name})
  target_link_options(oanbv_fuzz_${name} PRIVATE -fsanitize=fuzzer)
  if(name STREQUAL "operator_json")
    target_link_libraries(oanbv_fuzz_${name} PRIVATE oanbv_pipeline)
  else()
    target_link_libraries(oanbv_fuzz_${name} PRIVATE oanbv_datasets oanbv_core)
  endif()
  add_dependencies(oanbv_fuzzers oanbv_fuzz_${name})
endforeach()

# The seed corpus, made from the fixtures (no binary files in the tree).
add_executable(oanbv_fuzz_seeds make_seeds.cc)
oanbv_apply_standard(oanbv_fuzz_seeds)
target_link_libraries(oanbv_fuzz_seeds PRIVATE oanbv_datasets oanbv_core ZLIB::ZLIB)
add_dependencies(oanbv_fuzzers oanbv_fuzz_seeds)
