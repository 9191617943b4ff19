// The baud rate a host has set on a pty, read from the master side. Kept in
// its own file because the kernel's termios2 (asm/termbits.h) cannot be
// included together with the C library's <termios.h>.
#include <asm/ioctls.h>
#include <asm/termbits.h>
#include <sys/ioctl.h>

namespace scanrig::sim {

int host_baud(int pty_fd) {
  struct termios2 t {};
  if (::ioctl(pty_fd, TCGETS2, &t) != 0) return 0;
  return static_cast<int>(t.c_ospeed);
}

}  // namespace scanrig::sim
