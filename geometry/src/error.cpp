#include "mirrorcal/geometry/error.hpp"

#include <mutex>

namespace mirrorcal {
namespace {
std::mutex& SinkMutex() {
  static std::mutex m;
  return m;
}
LogSink& Sink() {
  static LogSink sink;
  return sink;
}
}  // namespace

void SetLogSink(LogSink sink) {
  std::lock_guard<std::mutex> lock(SinkMutex());
  Sink() = std::move(sink);
}

void Log(LogLevel level, const std::string& message) {
  std::lock_guard<std::mutex> lock(SinkMutex());
  if (Sink()) Sink()(level, message);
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
