// The Slurm executor (executor.hpp): each run is one Slurm batch job, so that
// jobs use the cluster's nodes rather than the server's machine, and outlive
// the server.
//
// The job directory lives on a filesystem the server and the nodes share (the
// data directory; the usual layout of an HPC centre). For each run the server
// writes DIR/engine.sbatch and submits it with sbatch: one task with the job's
// threads as --cpus-per-task, requeueable (--requeue), signalled SIGTERM a
// lead time before its time limit (--signal=B:TERM@LEAD), the engine's output
// appended to DIR/engine.log. The script runs granflow-engine with its
// checkpoint and --resume and its reports appended to DIR/reports.bin
// (--report-file: delimited EngineReports, flushed per message), which the
// server follows. When the engine stops after a checkpoint (exit 75: Slurm's
// signal before the time limit, or a preemption) and the server has not asked
// for a cancel (DIR/cancel-requested), the script requeues its own job
// (scontrol requeue), which Slurm starts again later and which resumes from
// the checkpoint: a run longer than the time limit goes on over several
// allocations to the same result, bit for bit. Node failures requeue the job
// too (Slurm's own requeue of a --requeue job). The engine's exit is written
// to DIR/engine.exit ("exit N" or "signal N") before the script ends.
//
// State: `scontrol show job -o ID` every --slurm-poll seconds while no report
// comes: PENDING, CONFIGURING, REQUEUED, RUNNING, COMPLETING, SUSPENDED go on;
// COMPLETED and FAILED end with the engine's exit (DIR/engine.exit, else
// Slurm's ExitCode); CANCELLED, TIMEOUT, NODE_FAIL, OUT_OF_MEMORY, PREEMPTED,
// BOOT_FAIL, DEADLINE end the run as `lost` with that word. A job Slurm no
// longer knows (purged after MinJobAge) ends with DIR/engine.exit, or as lost.
// kill() is scancel (after writing DIR/cancel-requested); stop() is
// `scancel --signal=TERM --batch` (the engine checkpoints; the script then
// requeues unless a cancel was asked); detach() leaves the job to Slurm.
#pragma once

#include <string>
#include <vector>

#include "executor.hpp"

namespace granflow::server {

struct SlurmSettings {
  std::string partition, account, qos;  // sbatch --partition, --account, --qos (empty: Slurm's)
  std::string time_limit;               // sbatch --time (empty: the partition's)
  std::vector<std::string> extra;       // more sbatch options, as given (--slurm-options)
  int signal_lead = 120;                // seconds before the time limit to signal the engine
  double poll = 2.0;                    // seconds between state queries while no report comes
  std::string bin_dir;                  // where sbatch, scancel, scontrol are (empty: PATH)
};

class SlurmExecutor final : public Executor {
 public:
  explicit SlurmExecutor(const Config& config);
  const char* name() const override { return "slurm"; }
  std::unique_ptr<EngineRun> start(const RunRequest& run) override;
  std::unique_ptr<EngineRun> attach(const RunRequest& run, const std::string& external_id,
                                    std::uint64_t report_offset) override;
  bool runs_outlive_server() const override { return true; }

  // The batch script of a run (what start() writes to DIR/engine.sbatch).
  std::string script(const RunRequest& run) const;

 private:
  std::string tool(const char* name) const;  // bin_dir/name, or name
  std::string engine_;
  std::string engine_mpi_, mpiexec_;  // runs over ranks (RunRequest::ranks > 1)
  SlurmSettings settings_;
};

}  // namespace granflow::server
