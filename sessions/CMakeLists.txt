# sessions: the SQLite session store, decisions and audit trail, reports.
file(GLOB OANBV_SESSIONS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
oanbv_library(oanbv_sessions
  SOURCES ${OANBV_SESSIONS_SOURCES}
  DEPS oanbv_core SQLite::SQLite3)
