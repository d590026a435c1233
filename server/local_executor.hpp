// The local executor (executor.hpp): each run is a child process of the
// server, so that an engine crash fails that job and never the server.
//
// The child gets the report pipe as fd 3 (--report-fd 3), its stdout and
// stderr appended to the job's engine.log, an address-space limit
// (RLIMIT_AS) when the run has one, and PR_SET_PDEATHSIG(SIGKILL): if the
// server dies (even by SIGKILL) the engine dies with it and the job resumes
// from its last checkpoint when the server starts again. That signal is tied
// to the thread that forks, so start() must be called from a thread that lives
// as long as the server (JobManager's scheduler thread).
#pragma once

#include <string>
#include <vector>

#include "executor.hpp"

namespace granflow::server {

class LocalExecutor final : public Executor {
 public:
  // `engine_mpi` and `mpiexec`: for runs over ranks (RunRequest::ranks > 1;
  // the child is mpiexec, its ranks die with it, PR_SET_PDEATHSIG in
  // granflow-engine-mpi), empty where the server allows none.
  explicit LocalExecutor(std::string engine, std::string engine_mpi = {},
                         std::string mpiexec = {})
      : engine_(std::move(engine)),
        engine_mpi_(std::move(engine_mpi)),
        mpiexec_(std::move(mpiexec)) {}
  const char* name() const override { return "local"; }
  std::unique_ptr<EngineRun> start(const RunRequest& run) override;
  // Local runs die with the server: there is nothing to re-attach to.
  std::unique_ptr<EngineRun> attach(const RunRequest&, const std::string&, std::uint64_t) override {
    return nullptr;
  }
  bool runs_outlive_server() const override { return false; }

 private:
  std::string engine_, engine_mpi_, mpiexec_;
};

// What a job's engine gets in its environment beyond the server's own (both
// the engine and mpiexec's ranks): OpenMP's threads spin at most about 10 us
// at a barrier before they sleep (GOMP_SPINCOUNT=1000, the figure libgomp
// itself takes for threads that outnumber the cores), unless the server's
// environment chooses (OMP_WAIT_POLICY or GOMP_SPINCOUNT set: nothing
// added). libgomp's default spins about 3 ms: beside another busy process (a
// second job, or another session's work, which the kernel's autogroups give
// an equal share whatever its nice) a thread spins out its time slices
// waiting for a partner that is descheduled, and two threads ran 22x slower
// than with the bound; idle, the bound costs 0-3% (docs/engine.md, "What the
// parts cost"). `get` reads the server's environment (getenv).
std::vector<std::string> engine_environment(const char* (*get)(const char*));

// `argv` (argv[0] the program) run in `work_dir` as the executor runs the
// engine, without reports: what the server runs that is not a job's engine
// (granflow-engine summary). Returns how it ended.
RunEnd run_to_end(const std::vector<std::string>& argv, const std::string& work_dir,
                  const std::string& log_path);

}  // namespace granflow::server
