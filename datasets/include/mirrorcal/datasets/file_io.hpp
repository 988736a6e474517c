#pragma once
/// @file file_io.hpp
/// The one way mirrorcal writes a file, reads a whole text input, and escapes a JSON string.
/// Every writer of the project (calibration files, studies, eval sets, simulated captures, the
/// CLI's JSON) goes through these, so a crash never leaves half a file and every string in a
/// JSON document is valid JSON; every YAML input (capture manifest, cell file, calibration
/// file) is read through ReadTextFile and CheckYamlKeys, so a FIFO, a device or a huge file is
/// refused before it is read and a duplicate key is never silently resolved.

#include <cstdint>
#include <string>
#include <vector>

namespace mirrorcal::datasets {

/// Replaces `path` with `bytes` atomically and durably (POSIX):
///  1. a new temporary file beside the target (same directory, so the rename cannot cross file
///     systems), created exclusively with mode 0666 & ~umask like any new file;
///  2. write, fsync;
///  3. rename over the target (atomic: readers see the old or the new file, never a mix);
///  4. fsync the directory, so the rename itself survives a power cut.
/// On any failure the temporary file is removed and the previous target is left as it was.
/// An existing target keeps its permission bits. Temporaries left by writers of the same file
/// that were killed before their rename (their process no longer exists) are removed.
/// @throws InputError(path, "<file>", reason) naming the failed step and the system's error.
void WriteFileAtomically(const std::string& path, const std::string& bytes);

/// Refuses an output path that would overwrite an input: `out` names the same file as one of
/// `inputs` (after following symbolic links and hard links), or lies inside one of them that is
/// a directory (a capture: its manifest, clouds and truth files are inputs). Call it before
/// loading anything.
/// @param out output file the command will write
/// @param flag the flag that named it, for the error ("--out")
/// @param inputs input files and directories
/// @throws InputError("<cli>", flag, reason)
void CheckOutputIsNotInput(const std::string& out, const std::string& flag,
                           const std::vector<std::string>& inputs);

/// The largest text input ReadTextFile reads by default (16 MiB: the YAML inputs are a few kB).
inline constexpr std::uint64_t kMaxTextFileBytes = std::uint64_t{16} << 20;

/// "" when `path` names a regular file (after following symbolic links), else what it is
/// instead, for a message: "does not exist", "is a directory", "is a FIFO (named pipe)",
/// "is a device", "is a socket", "cannot be examined: <reason>".
std::string NotRegularFileReason(const std::string& path);

/// The whole contents of the regular file `path`, at most max_bytes long. A directory, FIFO,
/// device or socket is refused without reading from it (a FIFO would block, /dev/zero never
/// ends), and so is a file larger than max_bytes.
/// @param path file to read
/// @param what what the file is, for the message ("cell file")
/// @param max_bytes size limit
/// @throws InputError(path, "<file>", reason)
std::string ReadTextFile(const std::string& path, const std::string& what,
                         std::uint64_t max_bytes = kMaxTextFileBytes);

/// Checks the keys of every mapping of the (first) YAML document of `yaml`: a key given twice (YAML 1.2
/// requires unique keys; yaml-cpp would silently use the first) and a key that is not a
/// scalar (`? [a, b]`) are refused, and so is a document nested deeper than 64 levels or of
/// more than 10^6 nodes (alias expansion). Syntax errors are left to the caller's parser.
/// @throws InputError(source, "<path of the mapping>.<key>" or "<root>", reason)
void CheckYamlKeys(const std::string& yaml, const std::string& source);

/// The contents of a JSON string literal for `text` (RFC 8259 Sec. 7), without the quotes:
/// `"` and `\` are escaped, \b \f \n \r \t by their short forms, every other control character
/// below U+0020 as \u00XX. Bytes >= 0x80 pass through unchanged (UTF-8 stays UTF-8).
std::string JsonEscape(const std::string& text);

/// `text` as a quoted JSON string: "\"" + JsonEscape(text) + "\"".
std::string JsonString(const std::string& text);

}  // namespace mirrorcal::datasets
