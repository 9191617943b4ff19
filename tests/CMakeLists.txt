include(GoogleTest)

# One executable per folder, mirroring the source tree. Each test case is
# its own ctest test, except with ONE_PROCESS: then the executable is one
# test, so that a fixture's SetUpTestSuite (a simulated station) is made once
# instead of once per case. Such a test is long (one process for every case),
# so its COST makes ctest start it first rather than last on a fresh tree,
# where ctest has no timings of its own.
function(scanrig_test name)
  cmake_parse_arguments(T "ONE_PROCESS" "LABEL" "SOURCES;LIBS;ENVIRONMENT" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main scanrig_warnings)
  target_compile_definitions(${name} PRIVATE
    SCANRIG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(T_ONE_PROCESS)
    add_test(NAME ${name} COMMAND ${name})
    set_tests_properties(${name} PROPERTIES LABELS ${T_LABEL} ENVIRONMENT "${T_ENVIRONMENT}"
                                            TIMEOUT 3600 COST 1000)
  else()
    gtest_discover_tests(${name} PROPERTIES LABELS ${T_LABEL} ENVIRONMENT "${T_ENVIRONMENT}"
                         DISCOVERY_TIMEOUT 60)
  endif()
endfunction()

scanrig_test(core_tests LABEL unit
  SOURCES core/test_camera.cpp core/test_ptx.cpp core/test_camera_io.cpp core/test_scan.cpp
          core/test_tsai.cpp core/test_memory.cpp core/test_least_squares.cpp
  LIBS scanrig_core)
scanrig_test(registration_tests LABEL unit ONE_PROCESS
  SOURCES core/test_registration.cpp core/test_session_rig.cpp
  LIBS scanrig_core scanrig_sim)
find_package(TinyGLTF REQUIRED)
scanrig_test(texture_tests LABEL unit
  SOURCES core/test_texture.cpp
  LIBS scanrig_core scanrig_sim TinyGLTF::TinyGLTF)
scanrig_test(driver_tests LABEL drivers
  SOURCES drivers/test_lms_codec.cpp drivers/test_tcp_transport.cpp drivers/test_lms_scanner.cpp
          drivers/test_v4l2.cpp drivers/test_gpio.cpp drivers/test_remote.cpp
          drivers/test_recent_rate.cpp
  LIBS scanrig_drivers scanrig_sim)
# The codec's fuzz target. -DSCANRIG_FUZZ=ON links it with libFuzzer (needs
# a Clang whose library has std::expected: docs/development.md); otherwise a
# main of its own runs it on seeded damaged streams, as a test.
option(SCANRIG_FUZZ "Build the codec fuzz target with libFuzzer (Clang)" OFF)
add_executable(lms_codec_fuzz drivers/fuzz_lms_codec.cpp)
target_link_libraries(lms_codec_fuzz PRIVATE scanrig_drivers scanrig_warnings)
if(SCANRIG_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "SCANRIG_FUZZ needs Clang (libFuzzer); configure with CXX=clang++")
  endif()
  target_compile_definitions(lms_codec_fuzz PRIVATE SCANRIG_LIBFUZZER)
  target_compile_options(lms_codec_fuzz PRIVATE -fsanitize=fuzzer)
  target_link_options(lms_codec_fuzz PRIVATE -fsanitize=fuzzer)
else()
  add_test(NAME LmsCodecFuzz.SeededDamagedStreams COMMAND lms_codec_fuzz)
  set_tests_properties(LmsCodecFuzz.SeededDamagedStreams PROPERTIES LABELS drivers)
endif()

# libserialport cannot open a pty by itself; the shim lets it (see the file).
# It is built without sanitizers, since it is preloaded before their runtime.
add_library(pty_shim MODULE drivers/pty_shim.cpp)
set_target_properties(pty_shim PROPERTIES COMPILE_OPTIONS "" LINK_OPTIONS "")
target_link_libraries(pty_shim PRIVATE ${CMAKE_DL_LIBS})
# Under ASan its runtime must come first in the preload list.
set(pty_preload "$<TARGET_FILE:pty_shim>")
if(SCANRIG_SANITIZE)
  execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=libasan.so
                  OUTPUT_VARIABLE asan_runtime OUTPUT_STRIP_TRAILING_WHITESPACE)
  set(pty_preload "${asan_runtime}:${pty_preload}")
endif()
scanrig_test(serial_tests LABEL drivers
  SOURCES drivers/test_serial_pty.cpp
  LIBS scanrig_drivers scanrig_sim
  ENVIRONMENT "LD_PRELOAD=${pty_preload}")
add_dependencies(serial_tests pty_shim)
scanrig_test(daemon_tests LABEL unit
  SOURCES daemon/test_record_log.cpp daemon/test_session.cpp daemon/test_notify.cpp
          daemon/test_control.cpp daemon/test_processor.cpp daemon/test_head_track.cpp
          daemon/test_learned_rig.cpp
  LIBS scanrig_daemon scanrig_sim)
scanrig_test(config_tests LABEL unit
  SOURCES config/test_rig_config.cpp
  LIBS scanrig_config)
scanrig_test(simulator_tests LABEL unit
  SOURCES simulators/test_world.cpp simulators/test_station.cpp
  LIBS scanrig_sim)
scanrig_test(tools_tests LABEL functional
  SOURCES tools/test_cli.cpp
  LIBS scanrig_tools scanrig_sim)
target_compile_definitions(tools_tests PRIVATE
  SCANRIG_BIN="$<TARGET_FILE:scanrig>" SCANRIG_SIM_BIN="$<TARGET_FILE:scanrig-sim>")
add_dependencies(tools_tests scanrig scanrig-sim)

# The systemd unit as systemd reads it (skipped without systemd-analyze).
add_test(NAME Systemd.UnitVerifiesCleanAndRatesAtMost2
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/systemd/check_unit.sh
                 ${PROJECT_SOURCE_DIR}/systemd/scanrig.service $<TARGET_FILE:scanrig>)
set_tests_properties(Systemd.UnitVerifiesCleanAndRatesAtMost2 PROPERTIES
                     LABELS functional SKIP_RETURN_CODE 77)

# scanrigd in its own process against scanrig-sim rig.
scanrig_test(scanrigd_tests LABEL functional
  SOURCES daemon/test_scanrigd.cpp
  LIBS scanrig_daemon scanrig_sim)
target_compile_definitions(scanrigd_tests PRIVATE
  SCANRIGD_BIN="$<TARGET_FILE:scanrigd>" SCANRIGCTL_BIN="$<TARGET_FILE:scanrigctl>"
  SCANRIG_SIM_BIN="$<TARGET_FILE:scanrig-sim>" SCANRIG_PTY_PRELOAD="${pty_preload}")
add_dependencies(scanrigd_tests scanrigd scanrigctl scanrig-sim pty_shim)
