#pragma once
/// @file error.hpp
/// mirrorcal's single error policy (see docs/conventions.md):
///  - programmer errors (violated preconditions) fail MIRRORCAL_CHECK, which throws
///    mirrorcal::LogicError with the source location;
///  - bad configuration or input is rejected at the API boundary with mirrorcal::InputError,
///    which names the file (or "<options>") and the field;
///  - numerical failure is a status in a Summary / result struct, never an exception and never a
///    silent identity.
/// Library code never prints: it logs through SetLogSink(), which apps wire to stderr.

#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>

namespace mirrorcal {

/// A violated precondition: a bug in the caller.
class LogicError : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

/// Bad user input or configuration. `source()` is the file path (or "<options>", "<cli>"),
/// `field()` the offending key or field path, e.g. "scans[2].tilt_rad".
class InputError : public std::runtime_error {
 public:
  InputError(std::string source, std::string field, const std::string& message)
      : std::runtime_error(source + ": field '" + field + "': " + message),
        source_(std::move(source)),
        field_(std::move(field)) {}
  const std::string& source() const { return source_; }
  const std::string& field() const { return field_; }

 private:
  std::string source_;
  std::string field_;
};

/// The one Validate convention of mirrorcal's options structs (after Ceres'
/// Solver::Options::IsValid): `std::string Validate() const` returns "" when every field is in
/// range, else "<field path>: <reason>" for the first offending field, where a nested options
/// struct prefixes its member name ("ransac.inlier_m: must be > 0"). Validate never throws;
/// API boundaries turn its message into an InputError with ThrowIfInvalid.
/// Prefixes a nested struct's Validate() message with its member name ("" stays "").
inline std::string NestedError(const std::string& member, const std::string& error) {
  return error.empty() ? error : member + "." + error;
}
/// Throws InputError(source, <field path>, <reason>) when `error` (a Validate() message) is not
/// empty.
void ThrowIfInvalid(const std::string& error, const std::string& source = "<options>");

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

/// The one logging hook. The default sink discards everything (library code never prints).
using LogSink = std::function<void(LogLevel, const std::string&)>;

/// How the library calls a sink when several of its threads log at once.
enum class SinkCalls {
  /// One call at a time, under the library's lock: the sink need not be thread-safe (the
  /// apps' stderr sinks, counters). The sink must not wait for a lock that another thread may
  /// hold while it logs.
  kSerialized,
  /// No library lock is held while the sink runs; calls may overlap, so the sink serialises
  /// itself. For sinks that take a lock of their own which a logging thread may already hold,
  /// as a Python callable does with the GIL (thread A in the sink waiting for the GIL under the
  /// library's lock, thread B holding the GIL and logging: a deadlock with kSerialized).
  kConcurrent,
};

/// Replaces the sink. A Log() call that already took the previous sink finishes with it (it is
/// destroyed after its last call returns, possibly on a logging thread).
void SetLogSink(LogSink sink, SinkCalls calls = SinkCalls::kSerialized);
void Log(LogLevel level, const std::string& message);

namespace internal {
[[noreturn]] void CheckFailed(const char* expr, const char* file, int line, const std::string& msg);
}  // namespace internal

}  // namespace mirrorcal

#define MIRRORCAL_CHECK(cond, msg)                                                  \
  do {                                                                              \
    if (!(cond)) {                                                                  \
      std::ostringstream mirrorcal_check_os_;                                       \
      mirrorcal_check_os_ << msg;                                                   \
      ::mirrorcal::internal::CheckFailed(#cond, __FILE__, __LINE__,                 \
                                         mirrorcal_check_os_.str());                \
    }                                                                               \
  } while (false)
