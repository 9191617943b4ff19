add_library(scanrig_tools info.cpp register.cpp texture.cpp learned_rig.cpp)
target_include_directories(scanrig_tools PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_tools PUBLIC scanrig_core scanrig_config nlohmann_json::nlohmann_json PRIVATE scanrig_warnings)

add_executable(scanrig scanrig_main.cpp)
target_link_libraries(scanrig PRIVATE scanrig_tools CLI11::CLI11 scanrig_warnings)
