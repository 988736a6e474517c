// The log hook: kSerialized sinks are never entered twice at once; kConcurrent sinks run with no
// library lock held, so a sink that waits for another logging thread (as a Python sink waits for
// the GIL) cannot deadlock; replacing a sink while threads log is safe.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal {
namespace {

struct ResetSink {
  ~ResetSink() { SetLogSink({}); }
};

TEST(LogSink, SerializedSinkIsNeverEnteredConcurrently) {
  ResetSink reset;
  std::atomic<int> inside{0}, most{0}, calls{0};
  SetLogSink([&](LogLevel, const std::string&) {
    const int now = ++inside;
    int m = most.load();
    while (now > m && !most.compare_exchange_weak(m, now)) {
    }
    std::this_thread::yield();
    ++calls;
    --inside;
  });
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t)
    threads.emplace_back([] {
      for (int i = 0; i < 500; ++i) Log(LogLevel::kInfo, "m");
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(calls.load(), 8 * 500);
  EXPECT_EQ(most.load(), 1);
}

// Two threads each log once; the sink returns only when both are inside it (a rendezvous, as a
// Python sink's wait for the GIL held by another logging thread). With the library's lock held
// around the call, the second thread could never enter: the wait times out.
TEST(LogSink, ConcurrentSinkRunsWithoutTheLibraryLock) {
  ResetSink reset;
  std::mutex m;
  std::condition_variable cv;
  int arrived = 0;
  std::atomic<int> met{0};
  SetLogSink(
      [&](LogLevel, const std::string&) {
        std::unique_lock<std::mutex> lock(m);
        ++arrived;
        cv.notify_all();
        if (cv.wait_for(lock, std::chrono::seconds(10), [&] { return arrived >= 2; })) ++met;
      },
      SinkCalls::kConcurrent);
  std::thread a([] { Log(LogLevel::kInfo, "a"); });
  std::thread b([] { Log(LogLevel::kInfo, "b"); });
  a.join();
  b.join();
  EXPECT_EQ(met.load(), 2);
}

TEST(LogSink, ReplacingTheSinkWhileThreadsLogIsSafe) {
  ResetSink reset;
  std::atomic<long> total{0};
  std::atomic<bool> stop{false};
  std::vector<std::thread> loggers;
  for (int t = 0; t < 4; ++t)
    loggers.emplace_back([&] {
      while (!stop) Log(LogLevel::kDebug, "x");
    });
  for (int i = 0; i < 2000; ++i) {
    // Each sink owns state that dies with it: a call on a destroyed sink would read freed
    // memory (the asan preset checks).
    auto owned = std::make_shared<std::vector<int>>(16, i);
    SetLogSink(
        [owned, &total](LogLevel, const std::string&) { total += (*owned)[15] >= 0 ? 1 : 0; },
        i % 2 ? SinkCalls::kConcurrent : SinkCalls::kSerialized);
  }
  SetLogSink({});
  stop = true;
  for (auto& th : loggers) th.join();
  const long after = total.load();
  Log(LogLevel::kInfo, "discarded");
  EXPECT_EQ(total.load(), after);  // the default sink discards
}

}  // namespace
}  // namespace mirrorcal
