// The engine's reports to the process that started it (--report-fd N): a
// stream of granflow.v1.EngineReport messages (proto/granflow/v1/
// engine_report.proto), each preceded by its size as a base-128 varint
// (protobuf's delimited format).
//
// A write that fails (EPIPE: the reader has gone, the server died) stops the
// reports for the rest of the run, which goes on: its checkpoints and its
// output file are what a restarted server resumes from. SIGPIPE must be
// ignored for that (main() does it), or the failing write would kill the run.
#pragma once

#include <string>

#include "granflow/v1/engine_report.pb.h"

namespace granflow::cli {

// Opens (creating) the report file PATH for --report-file: appended to, one
// whole report per write, so that a reader following the file (the server's
// Slurm executor, on a shared filesystem) sees each report as soon as it is
// written. A report cut short at the file's end (a run killed while writing
// it, a full disk) is cut off first, so that this run's reports follow the
// last whole one. Throws std::runtime_error.
int open_report_file(const std::string& path);

class Reporter {
 public:
  // fd < 0: no reports.
  explicit Reporter(int fd = -1) : fd_(fd) {}

  // Writes one report whole (retrying short writes and EINTR); false when
  // reports are off or have stopped.
  bool send(const v1::EngineReport& report);
  bool active() const { return fd_ >= 0; }
  // Why reports stopped, if they did ("" otherwise).
  const std::string& failure() const { return failure_; }

 private:
  int fd_;
  std::string failure_;
  std::string buffer_;
};

}  // namespace granflow::cli
