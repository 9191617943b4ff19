// The simulators' parallel loop over image rows (core/parallel.hpp).
#pragma once

#include "core/parallel.hpp"

namespace scanrig::sim {

template <class Fn>
void parallel_rows(int rows, int threads, Fn&& fn) {
  scanrig::parallel_for(rows, threads, std::forward<Fn>(fn));
}

}  // namespace scanrig::sim
