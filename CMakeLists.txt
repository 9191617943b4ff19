cmake_minimum_required(VERSION 3.25)
project(scanrig VERSION 0.1.0 LANGUAGES CXX)

# C++23 for std::expected (g++ 12 ships it); everything else is C++20.
set(CMAKE_CXX_STANDARD 23)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

# Every layer's errors are std::expected: say so at once when the compiler
# and its library lack it (Debian 12's clang 14 with libstdc++ 12 does).
include(CheckCXXSourceCompiles)
check_cxx_source_compiles("#include <expected>
int main() { std::expected<int, int> e = 1; return *e - 1; }" SCANRIG_HAS_STD_EXPECTED)
if(NOT SCANRIG_HAS_STD_EXPECTED)
  message(FATAL_ERROR "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION} has no std::expected "
          "(C++23): build with g++ 12 or later, or Clang 16 or later")
endif()

option(SCANRIG_WERROR "Treat warnings as errors" ON)
option(SCANRIG_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SCANRIG_BUILD_TESTS "Build the tests" ON)
option(SCANRIG_BUILD_BENCH "Build the benchmarks" ON)

# The programs' --version.
add_compile_definitions(SCANRIG_VERSION="${PROJECT_VERSION}")
include(GNUInstallDirs)

add_library(scanrig_warnings INTERFACE)
target_compile_options(scanrig_warnings INTERFACE -Wall -Wextra -Wshadow -Wnon-virtual-dtor
                       $<$<BOOL:${SCANRIG_WERROR}>:-Werror>)
if(SCANRIG_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)
find_package(spdlog REQUIRED)
pkg_check_modules(TOMLPP REQUIRED IMPORTED_TARGET tomlplusplus)

# Include paths are rooted at the top so code says #include "core/ptx.hpp".
add_subdirectory(core)
add_subdirectory(config)
add_subdirectory(drivers)
add_subdirectory(simulators)
add_subdirectory(tools)
add_subdirectory(daemon)

# What the Debian packages carry (debian/, docs/deploy.md): the daemon, its
# client and the offline tool with the unit, the udev rule and the default
# configuration in package scanrig; the simulators in scanrig-sim.
install(TARGETS scanrigd scanrigctl scanrig RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
        COMPONENT scanrig)
install(TARGETS scanrig-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT sim)
# Debian 12 keeps units and udev rules in /lib (systemd.pc and udev.pc say
# so); under another prefix they go beside it.
if(CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  set(SCANRIG_LIBDIR_ROOT /lib)
else()
  set(SCANRIG_LIBDIR_ROOT lib)
endif()
install(FILES systemd/scanrig.service DESTINATION ${SCANRIG_LIBDIR_ROOT}/systemd/system
        COMPONENT scanrig)
install(FILES systemd/60-scanrig-gpio.rules DESTINATION ${SCANRIG_LIBDIR_ROOT}/udev/rules.d
        COMPONENT scanrig)
install(FILES config/scanrig.toml DESTINATION ${CMAKE_INSTALL_FULL_SYSCONFDIR}/scanrig
        COMPONENT scanrig)
install(FILES README.md docs/architecture.md docs/config.md docs/daemon.md docs/deploy.md
              docs/registration.md docs/texture.md
        DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT scanrig)

if(SCANRIG_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(SCANRIG_BUILD_BENCH)
  add_subdirectory(bench)
endif()
