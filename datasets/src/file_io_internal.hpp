#pragma once
// Private to datasets: the unique suffix of the temporary names the atomic writer (file_io.cpp)
// and the capture saver (a temporary directory renamed into place) use. Not installed.
#include <string>

namespace mirrorcal::datasets::internal {

/// "<pid>-<counter>": distinct for concurrent writers of one process (the counter) and of
/// several processes (the pid).
std::string UniqueSuffix();

/// Removes the entries of `dir` named `prefix` + "<pid>-..." whose process no longer exists:
/// the temporaries of a writer killed before its rename. Entries of live processes (and of
/// this one) are left alone; failures to remove are ignored (the next writer tries again).
void RemoveStaleTemporaries(const std::string& dir, const std::string& prefix);

}  // namespace mirrorcal::datasets::internal
