// A minimal parallel loop: items handed out one at a time to a fixed number
// of threads that are joined before returning.
#pragma once

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace scanrig {

// threads <= 0: one per hardware thread.
inline int worker_count(int threads, int items) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return std::clamp(threads, 1, std::max(1, items));
}

template <class Fn>
void parallel_for(int items, int threads, Fn&& fn) {
  threads = worker_count(threads, items);
  std::atomic<int> next{0};
  auto work = [&] {
    for (int i = next++; i < items; i = next++) fn(i);
  };
  std::vector<std::jthread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(work);
  work();
}

}  // namespace scanrig
