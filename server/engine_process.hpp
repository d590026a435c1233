// One run of the engine (granflow-engine run) as a child process, so that an
// engine crash fails that job and never the server.
//
// The child gets the report pipe as fd 3 (--report-fd 3), its stdout and
// stderr appended to the job's engine.log, and PR_SET_PDEATHSIG(SIGKILL): if
// the server dies (even by SIGKILL) the engine dies with it and the job
// resumes from its last checkpoint when the server starts again. That signal
// is tied to the thread that forks, so spawn() must be called from a thread
// that lives as long as the server (JobManager's scheduler thread).
#pragma once

#include <sys/types.h>

#include <cstdint>

#include <functional>
#include <string>
#include <vector>

#include "granflow/v1/engine_report.pb.h"

namespace granflow::server {

struct ExitStatus {
  bool exited = false;  // exited normally with `code`
  int code = 0;
  int signal = 0;       // killed by this signal (when !exited)
  bool bad_report = false;  // the child wrote something that is not a report: killed
  std::string describe() const;  // "exit code 1", "signal 11 (Segmentation fault)"
};

class EngineProcess {
 public:
  // Starts `argv` (argv[0] the engine's path) in `work_dir`, output to
  // `log_path`, under an address-space limit of `memory_limit` bytes
  // (RLIMIT_AS; 0: none): an engine that needs more fails to allocate and
  // ends with std::bad_alloc in its error. Throws std::runtime_error when fork
  // or the pipe fails; an exec failure shows as exit code 127 and a line in
  // the log.
  EngineProcess(const std::vector<std::string>& argv, const std::string& work_dir,
                const std::string& log_path, std::uint64_t memory_limit = 0);
  ~EngineProcess();  // kills (SIGKILL) and reaps a child still running
  EngineProcess(const EngineProcess&) = delete;
  EngineProcess& operator=(const EngineProcess&) = delete;

  pid_t pid() const { return pid_; }

  // Reads reports until the pipe closes (the child exited or closed fd 3),
  // calling `on_report` for each; then reaps the child and returns how it
  // ended. A malformed report ends the reading (the child is then waited for).
  ExitStatus run(const std::function<void(const v1::EngineReport&)>& on_report);

  void signal(int sig) const;  // to the child, if still running

 private:
  pid_t pid_ = -1;
  int read_fd_ = -1;
  bool reaped_ = false;
};

// The last `max_lines` lines of a text file ("" if unreadable).
std::string tail_lines(const std::string& path, int max_lines);

}  // namespace granflow::server
