# Cross-compiling scanrig for an arm64 Debian 12 head: Debian's cross
# compiler (crossbuild-essential-arm64) against a sysroot of Debian's arm64
# packages, which scripts/arm64.sh makes. Programs built for the target run
# on the build machine under qemu-aarch64-static with the sysroot as their
# root for libraries (-L), so ctest and gtest_discover_tests work unchanged.
#
#   cmake -S . -B build/arm64 -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake \
#         -DSCANRIG_SYSROOT=/path/to/sysroot
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)

if(NOT SCANRIG_SYSROOT AND DEFINED ENV{SCANRIG_SYSROOT})
  set(SCANRIG_SYSROOT "$ENV{SCANRIG_SYSROOT}")
endif()
if(NOT SCANRIG_SYSROOT OR NOT EXISTS "${SCANRIG_SYSROOT}/usr/include/aarch64-linux-gnu")
  message(FATAL_ERROR "SCANRIG_SYSROOT must name an arm64 Debian sysroot "
                      "(scripts/arm64.sh makes one); got '${SCANRIG_SYSROOT}'")
endif()
set(SCANRIG_SYSROOT "${SCANRIG_SYSROOT}" CACHE PATH "arm64 Debian sysroot" FORCE)
# try_compile projects read this file again and need the sysroot too.
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES SCANRIG_SYSROOT)

set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_SYSROOT "${SCANRIG_SYSROOT}")
set(CMAKE_FIND_ROOT_PATH "${SCANRIG_SYSROOT}")
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)

# pkg-config (libserialport, libgpiod, libsystemd, toml++) from the sysroot only.
set(ENV{PKG_CONFIG_SYSROOT_DIR} "${SCANRIG_SYSROOT}")
set(ENV{PKG_CONFIG_LIBDIR}
    "${SCANRIG_SYSROOT}/usr/lib/aarch64-linux-gnu/pkgconfig:${SCANRIG_SYSROOT}/usr/lib/pkgconfig:${SCANRIG_SYSROOT}/usr/share/pkgconfig")
set(ENV{PKG_CONFIG_PATH} "")

# The sysroot's libraries need one another at link time.
set(CMAKE_EXE_LINKER_FLAGS_INIT
    "-Wl,-rpath-link,${SCANRIG_SYSROOT}/usr/lib/aarch64-linux-gnu -Wl,-rpath-link,${SCANRIG_SYSROOT}/lib/aarch64-linux-gnu")
set(CMAKE_SHARED_LINKER_FLAGS_INIT "${CMAKE_EXE_LINKER_FLAGS_INIT}")
set(CMAKE_MODULE_LINKER_FLAGS_INIT "${CMAKE_EXE_LINKER_FLAGS_INIT}")

set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64-static -L "${SCANRIG_SYSROOT}")
