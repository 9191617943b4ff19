# The acquisition daemon's layers. record_log: the session store's
# append-only, checksummed record file; session: a session's directory;
# notify: systemd's readiness, status and watchdog; control: the JSON-lines
# control socket.
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_library(scanrig_daemon record_log.cpp session.cpp notify.cpp control.cpp processor.cpp
  daemon.cpp)
target_include_directories(scanrig_daemon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_daemon PUBLIC scanrig_core scanrig_config scanrig_drivers
                      nlohmann_json::nlohmann_json PRIVATE scanrig_tools spdlog::spdlog PkgConfig::SYSTEMD scanrig_warnings)

add_executable(scanrigd scanrigd_main.cpp)
target_link_libraries(scanrigd PRIVATE scanrig_daemon spdlog::spdlog PkgConfig::SYSTEMD CLI11::CLI11
                      scanrig_warnings)
add_executable(scanrigctl scanrigctl_main.cpp)
target_link_libraries(scanrigctl PRIVATE scanrig_daemon CLI11::CLI11 scanrig_warnings)
