// Test-only LD_PRELOAD shim that lets libserialport 0.1.1 open a
// pseudo-terminal, so the tests run the real serial backend on a pty.
//
// libserialport needs two things a pty lacks: an entry under /sys/class/tty/
// (sp_get_port_by_name reads the link /sys/class/tty/<dev> and lstat()s it),
// and the modem-line ioctls (sp_open calls TIOCMGET, which a pty refuses).
// The shim answers the sysfs lookups for /dev/pts/N as a virtual, native
// port, and keeps a per-fd modem-line word for TIOCMGET/TIOCMSET/TIOCMBIS/
// TIOCMBIC on pty slaves. Everything else goes to the C library untouched.
#include <dlfcn.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <mutex>

namespace {

constexpr char kPtsSysfs[] = "/sys/class/tty/pts/";

bool is_pts_sysfs(const char* path) {
  return path && std::strncmp(path, kPtsSysfs, sizeof kPtsSysfs - 1) == 0;
}

// UNIX98 pty slaves have majors 136-143.
bool is_pty_slave(int fd) {
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISCHR(st.st_mode)) return false;
  const unsigned m = major(st.st_rdev);
  return m >= 136 && m <= 143;
}

std::mutex g_lock;
int g_modem[1024];  // modem-line bits per fd, for the fds a process has

template <typename F>
F next(const char* name) {
  return reinterpret_cast<F>(::dlsym(RTLD_NEXT, name));
}

}  // namespace

extern "C" {

ssize_t readlink(const char* path, char* buf, size_t size) {
  if (is_pts_sysfs(path)) {
    // The shape of a real virtual tty's link, e.g. ../../devices/virtual/tty/ttyS9.
    const int n =
        std::snprintf(buf, size, "../../../devices/virtual/tty/pts%s", path + sizeof kPtsSysfs - 1);
    return n < 0 ? -1 : static_cast<ssize_t>(std::min<size_t>(size_t(n), size));
  }
  static auto real = next<ssize_t (*)(const char*, char*, size_t)>("readlink");
  return real(path, buf, size);
}

static int fake_link_stat(struct stat* st) {
  std::memset(st, 0, sizeof *st);
  st->st_mode = S_IFLNK | 0777;
  return 0;
}

int __lxstat(int ver, const char* path, struct stat* st) {
  if (is_pts_sysfs(path)) return fake_link_stat(st);
  static auto real = next<int (*)(int, const char*, struct stat*)>("__lxstat");
  return real(ver, path, st);
}

int lstat(const char* path, struct stat* st) {
  if (is_pts_sysfs(path)) return fake_link_stat(st);
  static auto real = next<int (*)(const char*, struct stat*)>("lstat");
  return real(path, st);
}

int ioctl(int fd, unsigned long request, ...) {
  va_list ap;
  va_start(ap, request);
  void* arg = va_arg(ap, void*);
  va_end(ap);
  static auto real = next<int (*)(int, unsigned long, void*)>("ioctl");
  const bool modem =
      request == TIOCMGET || request == TIOCMSET || request == TIOCMBIS || request == TIOCMBIC;
  if (!modem || fd < 0 || fd >= 1024 || !is_pty_slave(fd)) return real(fd, request, arg);
  if (!arg) {
    errno = EFAULT;
    return -1;
  }
  std::lock_guard lock(g_lock);
  int& bits = g_modem[fd];
  const int v = *static_cast<int*>(arg);
  if (request == TIOCMGET)
    // The far end is always there: carrier, data set ready, clear to send.
    *static_cast<int*>(arg) = bits | TIOCM_CAR | TIOCM_DSR | TIOCM_CTS;
  else if (request == TIOCMSET)
    bits = v;
  else if (request == TIOCMBIS)
    bits |= v;
  else
    bits &= ~v;
  return 0;
}

}  // extern "C"
