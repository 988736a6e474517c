#pragma once
// Private to datasets: the unique suffix of the temporary names the atomic writer (file_io.cpp)
// and the capture saver (a temporary directory renamed into place) use. Not installed.
#include <string>

namespace mirrorcal::datasets::internal {

/// "<pid>-<counter>": distinct for concurrent writers of one process (the counter) and of
/// several processes (the pid).
std::string UniqueSuffix();

}  // namespace mirrorcal::datasets::internal
