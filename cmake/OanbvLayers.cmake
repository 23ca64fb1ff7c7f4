# The one-way dependencies of DESIGN.md, enforced at configure time: every
# project include ("core/...", "render/...", "datasets/...", "sessions/...",
# "app/...") in a folder must name that folder or one it may depend on.
# A violation stops the configure with the file, line and the rule.

# oanbv_check_layer(FOLDER MAY_INCLUDE folder...)
function(oanbv_check_layer folder)
  cmake_parse_arguments(ARG "" "" "MAY_INCLUDE" ${ARGN})
  file(GLOB_RECURSE files CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/${folder}/*.h
       ${PROJECT_SOURCE_DIR}/${folder}/*.cc)
  set(violations "")
  foreach(f ${files})
    file(STRINGS ${f} lines REGEX "^[ \t]*#[ \t]*include[ \t]*\"(core|render|datasets|sessions|app)/")
    foreach(line ${lines})
      string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]*\"([^\"]+)\".*" "\\1" inc "${line}")
      set(ok FALSE)
      foreach(allowed ${folder} ${ARG_MAY_INCLUDE})
        string(LENGTH "${allowed}/" n)
        string(SUBSTRING "${inc}" 0 ${n} head)
        if(head STREQUAL "${allowed}/")
          set(ok TRUE)
        endif()
      endforeach()
      if(NOT ok)
        file(RELATIVE_PATH rel ${PROJECT_SOURCE_DIR} ${f})
        list(APPEND violations "  ${rel} includes ${inc}")
      endif()
    endforeach()
  endforeach()
  if(violations)
    string(REPLACE ";" "\n" text "${violations}")
    message(FATAL_ERROR "layering: ${folder}/ may include only ${folder}/ and "
                        "${ARG_MAY_INCLUDE} (DESIGN.md, Layout):\n${text}")
  endif()
endfunction()

oanbv_check_layer(core/geometry)
oanbv_check_layer(core/body MAY_INCLUDE core/geometry)
oanbv_check_layer(core/perception MAY_INCLUDE core/geometry core/body)
oanbv_check_layer(core/planning MAY_INCLUDE core/geometry core/body core/perception)
oanbv_check_layer(core/baselines MAY_INCLUDE core/geometry core/body core/perception core/planning)
oanbv_check_layer(render MAY_INCLUDE core)
oanbv_check_layer(datasets MAY_INCLUDE core render)
oanbv_check_layer(sessions MAY_INCLUDE core)
oanbv_check_layer(app/pipeline MAY_INCLUDE core render datasets sessions)
oanbv_check_layer(app/experiments MAY_INCLUDE core render datasets sessions app/pipeline)
oanbv_check_layer(app/server MAY_INCLUDE core render datasets sessions app/pipeline)
oanbv_check_layer(app/cli MAY_INCLUDE core render datasets sessions app/pipeline app/experiments
                  app/server)
