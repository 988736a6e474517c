#include "mirrorcal/geometry/error.hpp"

#include <memory>
#include <mutex>

namespace mirrorcal {
namespace {
struct SinkState {
  std::shared_ptr<const LogSink> sink;  // null: discard
  SinkCalls calls = SinkCalls::kSerialized;
};
// The registry lock guards which sink is current (held only to copy a pointer); the call lock
// serialises kSerialized sinks. A kConcurrent sink runs with neither held.
std::mutex& RegistryMutex() {
  static std::mutex m;
  return m;
}
std::mutex& CallMutex() {
  static std::mutex m;
  return m;
}
SinkState& State() {
  static SinkState state;
  return state;
}
}  // namespace

void SetLogSink(LogSink sink, SinkCalls calls) {
  std::shared_ptr<const LogSink> next =
      sink ? std::make_shared<const LogSink>(std::move(sink)) : nullptr;
  std::shared_ptr<const LogSink> previous;  // destroyed after the lock is released
  {
    std::lock_guard<std::mutex> lock(RegistryMutex());
    previous = std::move(State().sink);
    State().sink = std::move(next);
    State().calls = calls;
  }
}

void Log(LogLevel level, const std::string& message) {
  std::shared_ptr<const LogSink> sink;
  SinkCalls calls;
  {
    std::lock_guard<std::mutex> lock(RegistryMutex());
    sink = State().sink;
    calls = State().calls;
  }
  if (!sink) return;
  if (calls == SinkCalls::kConcurrent) {
    (*sink)(level, message);
    return;
  }
  std::lock_guard<std::mutex> lock(CallMutex());
  (*sink)(level, message);
}

void ThrowIfInvalid(const std::string& error, const std::string& source) {
  if (error.empty()) return;
  const std::size_t colon = error.find(": ");
  if (colon == std::string::npos) throw InputError(source, "<options>", error);
  throw InputError(source, error.substr(0, colon), error.substr(colon + 2));
}

namespace internal {
void CheckFailed(const char* expr, const char* file, int line, const std::string& msg) {
  std::ostringstream os;
  os << file << ":" << line << ": check failed: " << expr;
  if (!msg.empty()) os << ": " << msg;
  throw LogicError(os.str());
}
}  // namespace internal
}  // namespace mirrorcal
