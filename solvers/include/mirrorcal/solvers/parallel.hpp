#pragma once
/// @file parallel.hpp
/// A static-partition parallel loop. Each index is processed exactly once by a pure function of
/// its inputs, so results do not depend on the number of threads (no reductions here: callers
/// write per-index outputs, or reduce afterwards in index order).

#include <algorithm>
#include <thread>
#include <vector>

#include <Eigen/Core>

namespace mirrorcal::solvers {

/// Calls body(begin, end) on `threads` contiguous chunks of [0, n) (the calling thread takes
/// the first). `threads` <= 1, or small n, runs inline.
template <typename Body>
void ParallelFor(Eigen::Index n, int threads, Body&& body) {
  const Eigen::Index t = std::max<Eigen::Index>(1, std::min<Eigen::Index>(threads, n / 1024 + 1));
  if (t <= 1) {
    body(Eigen::Index{0}, n);
    return;
  }
  const Eigen::Index chunk = (n + t - 1) / t;
  std::vector<std::thread> workers;
  for (Eigen::Index k = 1; k < t; ++k) {
    const Eigen::Index b = std::min(n, k * chunk), e = std::min(n, (k + 1) * chunk);
    workers.emplace_back([&body, b, e] { body(b, e); });
  }
  body(Eigen::Index{0}, std::min(n, chunk));
  for (auto& w : workers) w.join();
}

/// Calls task(i) for each i in [0, count) on up to `threads` threads, task i on thread
/// i % threads (static, so the assignment does not depend on timing). For a few coarse,
/// independent jobs, where ParallelFor's minimum chunk would run everything inline. `task` must
/// not throw (a worker's exception would terminate the program).
template <typename Task>
void ParallelTasks(int count, int threads, Task&& task) {
  const int t = std::max(1, std::min(threads, count));
  auto run = [&task, count, t](int k) {
    for (int i = k; i < count; i += t) task(i);
  };
  std::vector<std::thread> workers;
  for (int k = 1; k < t; ++k) workers.emplace_back(run, k);
  run(0);
  for (auto& w : workers) w.join();
}

}  // namespace mirrorcal::solvers
