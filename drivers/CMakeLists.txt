# Hardware drivers. lms_z210/: the scanner's byte protocol (codec); the
# transports (tcp_transport.cpp now; serial next), state machine, V4L2
# camera and GPIO come on top of it.
add_library(scanrig_drivers lms_z210/codec.cpp lms_z210/scanner.cpp tcp_transport.cpp)
target_include_directories(scanrig_drivers PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_drivers PUBLIC scanrig_core PRIVATE scanrig_warnings)
