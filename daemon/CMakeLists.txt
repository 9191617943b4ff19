# The acquisition daemon's layers. record_log: the session store's
# append-only, checksummed record file; session: a session's directory.
add_library(scanrig_daemon record_log.cpp session.cpp)
target_include_directories(scanrig_daemon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_daemon PUBLIC scanrig_core scanrig_config scanrig_drivers
                      PRIVATE nlohmann_json::nlohmann_json scanrig_warnings)
