#pragma once
/// @file file_io.hpp
/// The one way mirrorcal writes a file, and the one JSON string escaper. Every writer of the
/// project (calibration files, studies, eval sets, simulated captures, the CLI's JSON) goes
/// through these, so a crash never leaves half a file and every string in a JSON document is
/// valid JSON.

#include <string>

namespace mirrorcal::datasets {

/// Replaces `path` with `bytes` atomically and durably (POSIX):
///  1. a new temporary file beside the target (same directory, so the rename cannot cross file
///     systems), created exclusively with mode 0666 & ~umask like any new file;
///  2. write, fsync;
///  3. rename over the target (atomic: readers see the old or the new file, never a mix);
///  4. fsync the directory, so the rename itself survives a power cut.
/// On any failure the temporary file is removed and the previous target is left as it was.
/// The target's permissions are those of a new file, not the replaced file's.
/// @throws InputError(path, "<file>", reason) naming the failed step and the system's error.
void WriteFileAtomically(const std::string& path, const std::string& bytes);

/// The contents of a JSON string literal for `text` (RFC 8259 Sec. 7), without the quotes:
/// `"` and `\` are escaped, \b \f \n \r \t by their short forms, every other control character
/// below U+0020 as \u00XX. Bytes >= 0x80 pass through unchanged (UTF-8 stays UTF-8).
std::string JsonEscape(const std::string& text);

/// `text` as a quoted JSON string: "\"" + JsonEscape(text) + "\"".
std::string JsonString(const std::string& text);

}  // namespace mirrorcal::datasets
