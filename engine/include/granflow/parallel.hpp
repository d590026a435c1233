// How many OpenMP threads a loop over n grains gets. Each parallel region
// costs a fork and a barrier; below a few thousand grains per thread that
// costs more than it saves, and on a machine whose cores are busy with other
// work a barrier may wait a whole scheduler time slice for a descheduled
// thread. Small worlds therefore run on one thread whatever --threads says.
#pragma once

#include <omp.h>

#include <algorithm>
#include <cstddef>

namespace granflow {

inline constexpr std::size_t kGrainsPerThread = 2000;

inline int threads_for(std::size_t n) {
  const int wanted = static_cast<int>(std::max<std::size_t>(1, n / kGrainsPerThread));
  return std::clamp(wanted, 1, omp_get_max_threads());
}

}  // namespace granflow
