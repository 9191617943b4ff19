add_library(scanrig_sim scene.cpp worlds.cpp station.cpp lms_sim.cpp line_speed.cpp v4l2_sim.cpp gpio_sim.cpp
  device_server.cpp rig.cpp)
target_include_directories(scanrig_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_sim PUBLIC scanrig_core scanrig_config scanrig_drivers Threads::Threads
                      PRIVATE nlohmann_json::nlohmann_json scanrig_warnings)

add_executable(scanrig-sim main.cpp)
target_link_libraries(scanrig-sim PRIVATE scanrig_sim CLI11::CLI11 scanrig_warnings)
