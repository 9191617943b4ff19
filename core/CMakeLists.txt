add_library(scanrig_core
  scan.cpp
  camera.cpp
  camera_io.cpp
  photo.cpp
  least_squares.cpp
  tsai.cpp
  rescale.cpp
  registration.cpp
  session_rig.cpp
  atomic_file.cpp
  ptx.cpp
  mesh.cpp
  texture.cpp
  crc32.cpp
  memory.cpp
)
target_include_directories(scanrig_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scanrig_core
  PUBLIC opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d Eigen3::Eigen
  PRIVATE nlohmann_json::nlohmann_json scanrig_warnings)
