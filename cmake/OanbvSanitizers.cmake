# Sanitizer and fuzzing instrumentation for every project target.
#
#   -DOANBV_SANITIZE=address,undefined   ASan + UBSan (scripts/sanitize.sh asan)
#   -DOANBV_SANITIZE=thread              TSan (scripts/sanitize.sh tsan)
#   -DOANBV_FUZZ=ON                      also instrument for libFuzzer coverage and
#                                        build tests/fuzz (clang only)
#
# The flags are added with add_compile_options/add_link_options before any
# target is defined, so every library, test and program of the project gets
# them (third-party libraries from Debian stay uninstrumented). UBSan aborts
# on the first report (-fno-sanitize-recover) so a finding fails the test.
set(OANBV_SANITIZE "" CACHE STRING
    "Sanitizers for every project target: empty, address,undefined or thread")
option(OANBV_FUZZ "Instrument for libFuzzer and build the fuzz targets (clang)" OFF)

if(OANBV_SANITIZE OR OANBV_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "OANBV_SANITIZE/OANBV_FUZZ need clang (scripts/sanitize.sh sets it)")
  endif()
  if(OANBV_SANITIZE MATCHES "thread" AND OANBV_SANITIZE MATCHES "address")
    message(FATAL_ERROR "OANBV_SANITIZE: thread and address cannot be combined")
  endif()
  if(OANBV_FUZZ AND OANBV_SANITIZE MATCHES "thread")
    message(FATAL_ERROR "OANBV_FUZZ is meant for the address,undefined build")
  endif()
  set(_oanbv_san_flags -fno-omit-frame-pointer)
  if(OANBV_SANITIZE)
    list(APPEND _oanbv_san_flags -fsanitize=${OANBV_SANITIZE})
    if(OANBV_SANITIZE MATCHES "undefined")
      list(APPEND _oanbv_san_flags -fno-sanitize-recover=undefined)
    endif()
  endif()
  # Libraries get the coverage hooks only; each fuzz target links
  # -fsanitize=fuzzer itself (tests/fuzz), which brings libFuzzer's main.
  set(_oanbv_compile_flags ${_oanbv_san_flags})
  if(OANBV_FUZZ)
    list(APPEND _oanbv_compile_flags -fsanitize=fuzzer-no-link)
  endif()
  add_compile_options(${_oanbv_compile_flags})
  add_link_options(${_oanbv_san_flags})
  message(STATUS "oanbv: sanitizers '${OANBV_SANITIZE}', fuzzing ${OANBV_FUZZ}")
endif()
