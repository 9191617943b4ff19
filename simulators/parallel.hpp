// A minimal parallel loop for the simulators: rows handed out one at a time
// to a fixed number of threads that are joined before returning.
#pragma once

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace scanrig::sim {

template <class Fn>
void parallel_rows(int rows, int threads, Fn&& fn) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::min(threads, std::max(1, rows));
  std::atomic<int> next{0};
  auto work = [&] {
    for (int r = next++; r < rows; r = next++) fn(r);
  };
  std::vector<std::jthread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(work);
  work();
}

}  // namespace scanrig::sim
