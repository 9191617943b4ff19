# Hardware drivers. lms_z210/: the scanner's byte protocol (codec) and state
# machine; the transports under it (TCP, serial through libserialport);
# v4l2/: the camera driver over a system-call seam; GPIO through libgpiod v1.
pkg_check_modules(SERIALPORT REQUIRED IMPORTED_TARGET libserialport)
pkg_check_modules(GPIOD REQUIRED IMPORTED_TARGET libgpiod)
add_library(scanrig_drivers lms_z210/codec.cpp lms_z210/scanner.cpp tcp_transport.cpp
  serial_transport.cpp v4l2/camera.cpp v4l2/kernel.cpp gpio.cpp gpiod_gpio.cpp remote/wire.cpp
  remote/remote.cpp)
target_include_directories(scanrig_drivers PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_drivers PUBLIC scanrig_core PRIVATE scanrig_warnings PkgConfig::SERIALPORT
                      PkgConfig::GPIOD)
