// keep_freed_image_memory: a freed image's memory stays for the next one.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "core/memory.hpp"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace scanrig {
namespace {

TEST(Memory, AFreedImageBufferStaysInTheProcess) {
  if (!keep_freed_image_memory()) GTEST_SKIP() << "not glibc's allocator (or a sanitizer's)";
#if defined(__GLIBC__)
  {
    cv::Mat image(2000, 2000, CV_32F);  // 16 MB: by default a mapping of its own
    image.setTo(1);
  }
  // Freed into the heap, not unmapped (without the call: 11 kB free).
  EXPECT_GE(mallinfo2().fordblks, size_t{2000} * 2000 * sizeof(float));
#endif
}

}  // namespace
}  // namespace scanrig
