// granflow watch: the job's events as a progress bar, lines or events, and
// the snapshots it streams written as files.
#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "args.hpp"
#include "commands.hpp"
#include "connection.hpp"
#include "fetch.hpp"
#include "granflow/v1/service.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "status.hpp"
#include "study.hpp"
#include "watch.hpp"

namespace granflow::client {
namespace {

int terminal_columns() {
  winsize ws{};
  if (::ioctl(STDOUT_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 0) return ws.ws_col;
  if (const char* c = std::getenv("COLUMNS")) {
    const int n = std::atoi(c);
    if (n > 0) return n;
  }
  return 80;
}

// How watch prints: a bar redrawn in place (stdout a terminal), one line per
// progress event (stdout not a terminal), or one line per event (--events).
class WatchPrinter {
 public:
  enum class Mode { kBar, kLines, kEvents };

  WatchPrinter(std::string id, Mode mode) : id_(std::move(id)), mode_(mode) {}

  void event(const v1::JobEvent& e) {
    if (mode_ == Mode::kEvents) {
      std::printf("%s\n", event_line(e).c_str());
      return;
    }
    if (e.has_job()) {
      flush_pending();
      message("job " + id_ + ": " + v1::JobState_Name(e.job().state()));
    } else if (e.has_progress()) {
      if (mode_ == Mode::kLines) {
        // A log, not a screen: a line when the phase changes and otherwise
        // at most one per kLineSeconds; the last one held back is printed
        // before the next state change.
        const auto now = std::chrono::steady_clock::now();
        pending_ = progress_line(e.progress());
        if (e.progress().phase() != last_phase_ || now - last_line_ >= kLineSeconds) {
          last_phase_ = e.progress().phase();
          last_line_ = now;
          flush_pending();
        }
      } else {
        bar_ = progress_bar(e.progress(), terminal_columns());
        std::printf("\r\033[K%s", bar_.c_str());
        std::fflush(stdout);
      }
    }
  }

  // A line of its own; on a terminal above the bar, which is then redrawn.
  void message(const std::string& text) {
    if (mode_ == Mode::kEvents) return;
    if (mode_ == Mode::kBar && !bar_.empty()) {
      std::printf("\r\033[K%s\n%s", text.c_str(), bar_.c_str());
      std::fflush(stdout);
    } else {
      std::printf("%s\n", text.c_str());
    }
  }

  // "granflow: warning: ..." on stderr, off the bar's line.
  void warn(const std::string& text) {
    const bool redraw = mode_ == Mode::kBar && !bar_.empty();
    if (redraw) std::printf("\r\033[K");
    std::fflush(stdout);
    std::fprintf(stderr, "granflow: warning: %s\n", text.c_str());
    if (redraw) std::printf("%s", bar_.c_str());
    std::fflush(stdout);
  }

  // Leaves the last bar on screen and the cursor on a fresh line.
  void finish() {
    flush_pending();
    if (mode_ == Mode::kBar && !bar_.empty()) std::printf("\n");
    bar_.clear();
    std::fflush(stdout);
  }

 private:
  static constexpr std::chrono::seconds kLineSeconds{10};

  void flush_pending() {
    if (pending_.empty()) return;
    std::printf("%s\n", pending_.c_str());
    pending_.clear();
  }

  std::string id_;
  Mode mode_;
  std::string bar_;  // the bar on screen, empty if none
  // Lines mode: the progress line not yet printed, the last printed phase and time.
  std::string pending_;
  std::string last_phase_;
  std::chrono::steady_clock::time_point last_line_{};
};

}  // namespace

int watch(Connection& connection, const std::string& id, const WatchOptions& options) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // a reader of a pipe sees each line as it comes
  const auto mode = options.events                 ? WatchPrinter::Mode::kEvents
                    : ::isatty(STDOUT_FILENO) != 0 ? WatchPrinter::Mode::kBar
                                                   : WatchPrinter::Mode::kLines;
  WatchPrinter printer(id, mode);
  SnapshotAssembler assembler;

  std::optional<v1::Job> job;
  std::uint64_t last = 0;  // the number of the last event handled
  bool down = false;       // the server is away; since when
  std::chrono::steady_clock::time_point down_since{};
  for (;;) {
    grpc::ClientContext context;  // no deadline: a job runs as long as it runs
    connection.prepare(context);
    v1::WatchJobRequest request;
    request.set_id(id);
    // After a broken stream, from the event after the last one handled: the
    // server sends what was missed, once (its events are numbered on disk).
    if (last > 0) request.set_from_sequence(last + 1);
    std::unique_ptr<grpc::ClientReader<v1::JobEvent>> reader =
        connection.stub().WatchJob(&context, request);
    v1::JobEvent event;
    while (reader->Read(&event)) {
      down = false;
      // A state event repeats the number of the event it follows; anything
      // else at or below `last` was handled on the previous stream.
      if (event.sequence() <= last && !(event.has_job() && event.sequence() == last)) continue;
      if (event.has_job() && event.sequence() == last && job && event.job().state() == job->state())
        continue;
      last = std::max(last, event.sequence());
      printer.event(event);
      if (event.has_job()) job = event.job();
      if (!event.has_snapshot() || options.snapshot_dir.empty()) continue;
      std::optional<AssembledSnapshot> snapshot;
      try {
        snapshot = assembler.add(event.snapshot());
      } catch (const SnapshotError& e) {
        printer.warn(std::string(e.what()) + "; not written");
        continue;
      }
      if (!snapshot) continue;
      try {
        const auto path = write_snapshot(options.snapshot_dir, *snapshot);
        printer.message("snapshot frame " + std::to_string(snapshot->frame) + " -> " +
                        path.string());
      } catch (const std::exception& e) {
        printer.finish();
        context.TryCancel();
        reader->Finish();
        throw Failure(kExitOther, e.what());
      }
    }
    grpc::Status status = reader->Finish();
    if (status.ok()) break;
    // The server went away (a restart): watch again, for up to 10 minutes.
    // CANCELLED too: this client cancels no watch it goes on with, and a call
    // that comes in while the server shuts down ends so.
    const bool transient = status.error_code() == grpc::StatusCode::UNAVAILABLE ||
                           status.error_code() == grpc::StatusCode::CANCELLED;
    if (!transient || !options.reconnect) {
      printer.finish();
      throw RpcFailure(std::move(status));
    }
    const auto now = std::chrono::steady_clock::now();
    if (!down) {
      down = true;
      down_since = now;
      printer.warn(status.error_message() + "; watching again from event " +
                   std::to_string(last + 1));
    } else if (now - down_since > std::chrono::minutes(10)) {
      printer.finish();
      throw RpcFailure(std::move(status));
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  printer.finish();
  if (!options.snapshot_dir.empty()) {
    for (const std::string& frame : assembler.incomplete())
      std::fprintf(stderr, "granflow: snapshot %s incomplete, not written\n", frame.c_str());
  }

  if (!job) throw Failure(kExitOther, "the stream of job " + id + " ended without its state");
  const std::string state = v1::JobState_Name(job->state());
  switch (job->state()) {
    case v1::SUCCEEDED:
      return kExitOk;
    case v1::FAILED:
    case v1::CANCELLED:
      std::fprintf(stderr, "granflow: job %s %s%s%s\n", id.c_str(), state.c_str(),
                   job->error().empty() ? "" : ": ", job->error().c_str());
      return kExitJobFailed;
    default:
      throw Failure(kExitOther, "the stream of job " + id + " ended while it was " + state +
                                    "; watch it again");
  }
}

}  // namespace granflow::client
