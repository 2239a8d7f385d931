// Shared by the native kernels (dcn_cpu.cpp, scan_cpu.cpp): run body(lo, hi) over [0, n) split
// into contiguous ranges, one per thread (the calling thread takes the first). std::thread, not
// OpenMP, so the kernels never meet a second OpenMP runtime beside PyTorch's.
#pragma once

#include <algorithm>
#include <cstdint>
#include <thread>
#include <vector>

namespace ms {

template <typename F>
void run_parallel(int64_t n, int threads, F&& body) {
  threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads, n)));
  if (threads == 1) {
    body(int64_t(0), n);
    return;
  }
  std::vector<std::thread> pool;
  pool.reserve(threads - 1);
  const int64_t chunk = (n + threads - 1) / threads;
  for (int t = 1; t < threads; ++t) {
    const int64_t lo = t * chunk, hi = std::min(n, lo + chunk);
    if (lo < hi) pool.emplace_back([&body, lo, hi] { body(lo, hi); });
  }
  body(int64_t(0), std::min(n, chunk));
  for (auto& th : pool) th.join();
}

}  // namespace ms
