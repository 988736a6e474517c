#pragma once
/// @file parallel.hpp
/// The one way mirrorcal runs work on several threads (kernels, calibration stages, the
/// simulator's tiles, study groups). It lives beside the error policy at the bottom of the
/// dependency graph so that every folder can use it.
///
/// Determinism: each index is processed exactly once by a pure function of its inputs and
/// writes its own output slot, so results do not depend on the number of threads or on the
/// schedule (no reductions here: callers reduce afterwards, in index order).
/// Exceptions: a body that throws stops the hand-out of further work; after every thread has
/// joined, the exception of the lowest failed chunk or task index is rethrown on the caller.

#include <algorithm>
#include <atomic>
#include <exception>
#include <thread>
#include <vector>

#include <Eigen/Core>

namespace mirrorcal {

namespace internal {
// First exception by index among the failed work items.
class FirstError {
 public:
  explicit FirstError(std::size_t slots) : errors_(slots) {}
  void Set(std::size_t slot, std::exception_ptr e) {
    errors_[slot] = std::move(e);
    failed_.store(true, std::memory_order_relaxed);
  }
  bool failed() const { return failed_.load(std::memory_order_relaxed); }
  void Rethrow() const {
    for (const auto& e : errors_)
      if (e) std::rethrow_exception(e);
  }

 private:
  std::vector<std::exception_ptr> errors_;
  std::atomic<bool> failed_{false};
};
}  // namespace internal

/// Calls body(begin, end) on `threads` contiguous chunks of [0, n) (the calling thread takes
/// the first). `threads` <= 1, or n < 2048, runs inline.
template <typename Body>
void ParallelFor(Eigen::Index n, int threads, Body&& body) {
  const Eigen::Index t = std::max<Eigen::Index>(1, std::min<Eigen::Index>(threads, n / 1024 + 1));
  if (t <= 1) {
    body(Eigen::Index{0}, n);
    return;
  }
  const Eigen::Index chunk = (n + t - 1) / t;
  internal::FirstError errors(static_cast<std::size_t>(t));
  auto run = [&](Eigen::Index k) {
    try {
      body(std::min(n, k * chunk), std::min(n, (k + 1) * chunk));
    } catch (...) {
      errors.Set(static_cast<std::size_t>(k), std::current_exception());
    }
  };
  std::vector<std::thread> workers;
  for (Eigen::Index k = 1; k < t; ++k) workers.emplace_back(run, k);
  run(0);
  for (auto& w : workers) w.join();
  errors.Rethrow();
}

/// Calls task(i) for each i in [0, count) on up to `threads` threads (the caller is one of
/// them), handing indices out in increasing order as threads become free: for a few coarse
/// jobs of uneven cost, where ParallelFor's minimum chunk would run everything inline.
/// After a task throws, no new index is handed out.
template <typename Task>
void ParallelTasks(int count, int threads, Task&& task) {
  if (count <= 0) return;
  const int t = std::max(1, std::min(threads, count));
  internal::FirstError errors(static_cast<std::size_t>(count));
  std::atomic<int> next{0};
  auto run = [&] {
    for (int i = next++; i < count && !errors.failed(); i = next++) {
      try {
        task(i);
      } catch (...) {
        errors.Set(static_cast<std::size_t>(i), std::current_exception());
      }
    }
  };
  std::vector<std::thread> workers;
  for (int k = 1; k < t; ++k) workers.emplace_back(run);
  run();
  for (auto& w : workers) w.join();
  errors.Rethrow();
}

}  // namespace mirrorcal
