// The system calls the V4L2 camera driver makes, behind one seam: the
// production implementation is the kernel's; the simulated V4L2 device
// (simulators/v4l2_sim.hpp) implements the same calls with the ioctls' real
// semantics, so the tests run the real driver code. Every call returns what
// the C library would, with errno set on failure.
#pragma once

#include <poll.h>
#include <sys/types.h>

#include <cstddef>

namespace scanrig {

class V4l2Syscalls {
 public:
  virtual ~V4l2Syscalls() = default;
  virtual int open(const char* path, int flags) = 0;
  virtual int close(int fd) = 0;
  virtual int ioctl(int fd, unsigned long request, void* arg) = 0;
  virtual void* mmap(size_t length, int prot, int flags, int fd, off_t offset) = 0;
  virtual int munmap(void* addr, size_t length) = 0;
  virtual int poll(pollfd* fds, nfds_t n, int timeout_ms) = 0;
};

// The kernel's: ::open, ::ioctl, ... (retrying EINTR).
V4l2Syscalls& kernel_v4l2();

}  // namespace scanrig
