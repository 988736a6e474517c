#include "mirrorcal/geometry/parallel.hpp"

#include <gtest/gtest.h>

#include <stdexcept>
#include <vector>

namespace mirrorcal {
namespace {

TEST(ParallelTasks, RunsEachTaskOnceForAnyThreadCount) {
  for (int threads : {1, 2, 3, 8}) {
    std::vector<int> hits(7, 0);
    ParallelTasks(7, threads, [&](int i) { ++hits[i]; });  // distinct slots: no race
    EXPECT_EQ(hits, std::vector<int>(7, 1)) << threads << " threads";
  }
  int none = 0;
  ParallelTasks(0, 2, [&](int) { ++none; });
  EXPECT_EQ(none, 0);
}

TEST(ParallelTasks, RethrowsTheLowestFailedTaskOnTheCaller) {
  for (int threads : {1, 2, 4}) {
    try {
      ParallelTasks(16, threads, [](int i) {
        if (i == 3) throw std::runtime_error("task 3");
      });
      ADD_FAILURE() << "no exception with " << threads << " threads";
    } catch (const std::runtime_error& e) {
      EXPECT_STREQ(e.what(), "task 3");
    }
  }
}

TEST(ParallelFor, CoversTheRangeOnceInChunks) {
  for (int threads : {1, 2, 3}) {
    for (Eigen::Index n : {Eigen::Index{0}, Eigen::Index{5}, Eigen::Index{5000}}) {
      std::vector<int> hits(static_cast<std::size_t>(n), 0);
      ParallelFor(n, threads, [&](Eigen::Index b, Eigen::Index e) {
        for (Eigen::Index i = b; i < e; ++i) ++hits[static_cast<std::size_t>(i)];
      });
      EXPECT_EQ(hits, std::vector<int>(static_cast<std::size_t>(n), 1)) << n << " / " << threads;
    }
  }
}

TEST(ParallelFor, RethrowsAWorkersExceptionOnTheCaller) {
  // 8000 items on 2 threads: the second chunk [4000, 8000) runs on a worker thread.
  EXPECT_THROW(ParallelFor(8000, 2,
                           [](Eigen::Index b, Eigen::Index) {
                             if (b >= 4000) throw std::invalid_argument("worker");
                           }),
               std::invalid_argument);
}

}  // namespace
}  // namespace mirrorcal
