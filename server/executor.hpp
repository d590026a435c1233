// Where a job's engine runs. The job manager keeps the queue, the journal,
// the events and the API; an executor only starts, observes, stops and
// re-attaches to engine runs:
//
//   local  a child process of the server (local_executor.cpp): reports over a
//          pipe, killed with the server (PR_SET_PDEATHSIG), so after a restart
//          its jobs start again from their checkpoints;
//   slurm  one Slurm batch job per run (slurm_executor.cpp): reports appended
//          to a file in the job directory on the filesystem the server and
//          the nodes share, runs that outlive the server and are re-attached
//          from the journal (the Slurm job id) when it starts again.
//
// Either way the engine is `granflow-engine run` with the job's scene, its
// checkpoint and --resume (engine/cli/main.cpp); a run that stops for a
// checkpoint exits 75.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/v1/engine_report.pb.h"

namespace granflow::server {

struct Config;

// What one run is: the job, its directory, the engine's flags after
// "granflow-engine" (run scene.json -o result.h5 ... --checkpoint
// checkpoint.bin --resume; the executor adds how reports reach the server).
struct RunRequest {
  std::string job_id;
  std::string dir;  // the job directory (for Slurm, on the shared filesystem)
  std::vector<std::string> engine_args;
  int threads = 1;
  int ranks = 1;  // above 1: granflow-engine-mpi under mpiexec
  std::uint64_t memory_limit = 0;  // bytes of address space; 0: none
  int attempt = 1;                 // 1 for the first start
};

// How a run ended.
struct RunEnd {
  enum class How {
    exited,     // the engine exited with `code` (75: stopped after a checkpoint)
    signalled,  // the engine was killed by `signal`
    lost,       // the scheduler ended the run without the engine's exit (detail says how)
    detached,   // the server stopped watching it (shutdown); the run goes on (Slurm)
  };
  How how = How::lost;
  int code = 0;
  int signal = 0;
  bool bad_report = false;  // the engine wrote something that is not a report: stopped
  std::string detail;       // the scheduler's word: "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY", ...
  bool exited(int c) const { return how == How::exited && code == c; }
  std::string describe()
      const;  // "exit code 1", "signal 11 (Segmentation fault)", "Slurm: NODE_FAIL"
};

// One run, started or re-attached.
class EngineRun {
 public:
  virtual ~EngineRun() = default;
  // Reads the engine's reports until the run has ended, calling `on_report`
  // for each (in order, each once) with the offset in the report stream just
  // past it, and returns how it ended.
  using OnReport = std::function<void(const v1::EngineReport&, std::uint64_t offset)>;
  virtual RunEnd wait(const OnReport& on_report) = 0;
  virtual void stop() = 0;    // ask the engine to checkpoint and stop (SIGTERM; exit 75)
  virtual void kill() = 0;    // end it now (SIGKILL; for Slurm, scancel)
  virtual void detach() = 0;  // make wait() return (How::detached) without ending the run
  virtual std::string where() const = 0;        // for logs: "pid 4242", "Slurm job 17"
  virtual std::string external_id() const = 0;  // journaled to re-attach: "" (local), "17"
  virtual std::uint64_t report_offset() const = 0;  // bytes of reports read so far
  // The scheduler holds the run before it starts (Slurm's PENDING): no
  // report is due, so the stall watchdog leaves it alone.
  virtual bool waiting() const { return false; }
};

// The scheduler could not be asked to start a run now (sbatch failed: the
// controller down, a timeout): the job waits and is started again later,
// rather than failing for a moment's outage.
class ExecutorUnavailable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Executor {
 public:
  virtual ~Executor() = default;
  virtual const char* name() const = 0;  // "local", "slurm"
  // Starts a run; throws ExecutorUnavailable when the scheduler cannot take
  // it now, std::runtime_error when it cannot be started at all.
  virtual std::unique_ptr<EngineRun> start(const RunRequest& run) = 0;
  // The run `external_id` started before this server started, its reports
  // read up to `report_offset` (every one before was handled); nullptr when
  // it cannot be found (the job is then started again, resuming from its
  // checkpoint). Only an executor whose runs outlive the server re-attaches.
  virtual std::unique_ptr<EngineRun> attach(const RunRequest& run, const std::string& external_id,
                                            std::uint64_t report_offset) = 0;
  virtual bool runs_outlive_server() const = 0;
};

// The executor the settings ask for (--executor local|slurm).
std::unique_ptr<Executor> make_executor(const Config& config);

// The last `max_lines` lines of a text file ("" if unreadable).
std::string tail_lines(const std::string& path, int max_lines);

}  // namespace granflow::server
