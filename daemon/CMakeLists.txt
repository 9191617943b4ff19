# The acquisition daemon's layers. record_log: the session store's
# append-only, checksummed record file.
add_library(scanrig_daemon record_log.cpp)
target_include_directories(scanrig_daemon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_daemon PUBLIC scanrig_core PRIVATE scanrig_warnings)
