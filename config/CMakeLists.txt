add_library(scanrig_config rig_config.cpp)
target_include_directories(scanrig_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_config PUBLIC scanrig_core
                      PRIVATE scanrig_drivers PkgConfig::TOMLPP scanrig_warnings)
