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

#include <csignal>
#include <cstdint>
#include <string>
#include <vector>

#include "granflow/measure/fields.hpp"
#include "granflow/run/driver.hpp"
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

// The run's events as granflow.v1.EngineReport messages on --report-fd or
// --report-file (engine_report.proto), and the stop signal main() records
// (SIGTERM, SIGINT) as the run's stop.
class ReportObserver final : public run::Observer {
 public:
  ReportObserver(int fd, std::vector<measure::Field> snapshot_fields,
                 const volatile std::sig_atomic_t* stop_signal)
      : reporter_(fd), snapshot_fields_(std::move(snapshot_fields)), stop_signal_(stop_signal) {}

  bool wants_progress() const override { return reporter_.active(); }
  bool wants_fields() const override { return !snapshot_fields_.empty(); }
  int stop_signal() const override { return *stop_signal_; }

  void started(const run::Started& s) override;
  void progress(const run::Progress& p) override;
  // A snapshot of the asked fields, whole (the server splits it into parts).
  void fields(std::uint64_t frame, double time, const measure::FieldSample& sample) override;
  void checkpointed(const run::Checkpointed& c) override;
  void bed(const run::BedUsed& b) override;
  void finished(const run::Finished& f) override;

 private:
  Reporter reporter_;
  std::vector<measure::Field> snapshot_fields_;
  const volatile std::sig_atomic_t* stop_signal_;
};

}  // namespace granflow::cli
