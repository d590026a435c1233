#include "slurm_executor.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "config.hpp"
#include "report_reader.hpp"

namespace granflow::server {
namespace {

namespace fs = std::filesystem;

// A word in single quotes for bash: every ' becomes '\''.
std::string quoted(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') out.append("'\\''");
    else out.push_back(c);
  }
  return out.append("'");
}

// The file that tells Slurm job `id`'s batch script that granflow-server
// cancelled it (no requeue); one per Slurm job, so that a later submission
// of the same granflow job is not taken for cancelled.
std::string cancel_marker(const std::string& id) { return "cancel-requested." + id; }

struct Output {
  int status = -1;  // the exit code; -1 when it did not run or was killed
  std::string text;  // stdout and stderr
};

// Runs `argv` and returns its exit code and output (a Slurm command: quick).
Output capture(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) return {};
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    return {};
  }
  if (pid == 0) {
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    ::dup2(fds[1], STDOUT_FILENO);
    ::dup2(fds[1], STDERR_FILENO);
    const int null_fd = ::open("/dev/null", O_RDONLY);
    if (null_fd >= 0) ::dup2(null_fd, STDIN_FILENO);
    ::execvp(args[0], args.data());
    ::_exit(127);
  }
  ::close(fds[1]);
  Output out;
  char buf[4096];
  for (ssize_t n; (n = ::read(fds[0], buf, sizeof buf)) != 0;) {
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    out.text.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  out.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

// `scontrol show job -o ID` as key=value pairs; empty when Slurm does not
// know the job (any more); nullopt when Slurm could not be asked (the
// controller down or too slow: scontrol fails without saying the job is
// unknown), so that an outage is not taken for the job's end.
std::optional<std::map<std::string, std::string>> job_fields(const std::string& scontrol,
                                                             const std::string& id) {
  const Output o = capture({scontrol, "show", "job", "-o", id});
  std::map<std::string, std::string> fields;
  if (o.status != 0) {
    if (o.text.find("Invalid job id") != std::string::npos) return fields;
    return std::nullopt;
  }
  std::istringstream words(o.text);
  for (std::string w; words >> w;)
    if (const auto eq = w.find('='); eq != std::string::npos)
      fields.emplace(w.substr(0, eq), w.substr(eq + 1));
  return fields;
}

// DIR/engine.exit: "exit N" or "signal N", written by the batch script.
bool read_exit(const std::string& dir, RunEnd& end) {
  std::ifstream in(dir + "/engine.exit");
  std::string how;
  int n = 0;
  if (!(in >> how >> n)) return false;
  if (how == "exit") end.how = RunEnd::How::exited, end.code = n;
  else if (how == "signal") end.how = RunEnd::How::signalled, end.signal = n;
  else return false;
  return true;
}

class SlurmRun final : public EngineRun {
 public:
  // `pending`: sbatch has just queued it (Slurm starts it when it can).
  SlurmRun(std::string job, std::string dir, std::string scancel, std::string scontrol, double poll,
           std::uint64_t offset, bool pending)
      : job_(std::move(job)),
        dir_(std::move(dir)),
        scancel_(std::move(scancel)),
        scontrol_(std::move(scontrol)),
        poll_(poll),
        consumed_(offset),
        pending_(pending) {}

  RunEnd wait(const OnReport& on_report) override {
    auto last_query = std::chrono::steady_clock::now() - std::chrono::hours(1);
    for (;;) {
      const Drained got = drain(on_report);
      if (got == Drained::broken) {
        // Stopped, and waited for: a run started while this one still goes
        // on would share its checkpoint and result (and its batch script
        // would read the next run's cancel marker as its own).
        // A shutdown meanwhile leaves it to the next start, which attaches
        // to it, reads the same malformed report and comes here again.
        kill();
        while (!detached_ && !ended())
          std::this_thread::sleep_for(std::chrono::duration<double>(poll_));
        RunEnd end;
        if (detached_) {
          end.how = RunEnd::How::detached;
          return end;
        }
        end.bad_report = true;
        end.detail = "a malformed report in reports.bin";
        return end;
      }
      if (detached_) {
        RunEnd end;
        end.how = RunEnd::How::detached;
        return end;
      }
      if (got == Drained::reports) continue;
      const auto now = std::chrono::steady_clock::now();
      if (now - last_query >= std::chrono::duration<double>(poll_)) {
        last_query = now;
        if (std::optional<RunEnd> end = ended()) {
          drain(on_report);  // what the engine wrote before it ended
          return *end;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }

  void stop() override { capture({scancel_, "--batch", "--signal=TERM", job_}); }
  void kill() override {
    std::ofstream(dir_ + "/" + cancel_marker(job_)) << "cancelled by granflow-server\n";
    capture({scancel_, job_});
  }
  void detach() override { detached_ = true; }
  std::string where() const override { return "Slurm job " + job_; }
  std::string external_id() const override { return job_; }
  std::uint64_t report_offset() const override { return consumed_; }
  bool waiting() const override { return pending_; }

 private:
  // The run's end when Slurm says it has ended; nothing while it goes on, or
  // while Slurm cannot be asked (its reports are read on meanwhile).
  std::optional<RunEnd> ended() {
    const auto asked = job_fields(scontrol_, job_);
    if (!asked) {
      if (!unreachable_)
        spdlog::warn("{}: Slurm cannot be asked about it (scontrol fails); waiting", where());
      unreachable_ = true;
      return std::nullopt;
    }
    if (unreachable_) spdlog::info("{}: Slurm answers again", where());
    unreachable_ = false;
    const auto& f = *asked;
    RunEnd end;
    if (f.empty()) {  // purged from Slurm's memory: the script's word
      if (read_exit(dir_, end)) return end;
      end.detail = "Slurm no longer knows job " + job_ + " and it left no engine.exit";
      return end;
    }
    const std::string state = f.count("JobState") ? f.at("JobState") : "";
    pending_ = state == "PENDING" || state == "REQUEUED" || state == "CONFIGURING";
    static const char* going_on[] = {"PENDING", "CONFIGURING", "REQUEUED", "RUNNING", "COMPLETING",
                                     "SUSPENDED", "RESIZING", "REQUEUE_HOLD", "REQUEUE_FED",
                                     "SIGNALING", "STAGE_OUT"};
    for (const char* s : going_on)
      if (state == s) return std::nullopt;
    if (state == "COMPLETED" || state == "FAILED") {
      if (read_exit(dir_, end)) return end;
      // ExitCode=a:b: the batch script's exit code a, or the signal b.
      const std::string code = f.count("ExitCode") ? f.at("ExitCode") : "0:0";
      const int a = std::atoi(code.c_str());
      const int b =
          code.find(':') != std::string::npos ? std::atoi(code.c_str() + code.find(':') + 1) : 0;
      if (b != 0) end.how = RunEnd::How::signalled, end.signal = b;
      else end.how = RunEnd::How::exited, end.code = a;
      return end;
    }
    end.how = RunEnd::How::lost;
    end.detail = state.empty() ? std::string("an unknown state") : state;
    if (f.count("Reason") && f.at("Reason") != "None") end.detail += " (" + f.at("Reason") + ")";
    return end;
  }

  std::string job_, dir_, scancel_, scontrol_;
  double poll_;
  std::atomic<std::uint64_t> consumed_;  // bytes of reports.bin in whole reports handled
  std::atomic<bool> detached_{false};
  std::atomic<bool> pending_;
  bool unreachable_ = false;  // the last query of Slurm failed

  enum class Drained { nothing, reports, broken };

  // Reads the whole reports of DIR/reports.bin after consumed_. The bytes of
  // a report not yet whole are read again the next time: an engine started
  // again after a write cut short cuts them off and writes anew from there
  // (engine/cli/report.hpp), so the stream goes on at the last whole report.
  Drained drain(const OnReport& on_report) {
    const int fd = ::open((dir_ + "/reports.bin").c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return Drained::nothing;  // not started yet
    ReportReader reader;
    const std::uint64_t base = consumed_;
    std::uint64_t at = base;
    char buf[1 << 16];
    for (;;) {
      const ssize_t n = ::pread(fd, buf, sizeof buf, static_cast<off_t>(at));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      at += static_cast<std::uint64_t>(n);
      if (!reader.feed(buf, static_cast<std::size_t>(n),
                       [&](const v1::EngineReport& r, std::uint64_t consumed) {
                         on_report(r, base + consumed);
                       }))
        break;
    }
    ::close(fd);
    consumed_ = base + reader.consumed();
    if (reader.broken()) return Drained::broken;
    if (reader.consumed() == 0) return Drained::nothing;
    pending_ = false;  // a report: the engine runs
    return Drained::reports;
  }
};

}  // namespace

SlurmExecutor::SlurmExecutor(const Config& config)
    : engine_(config.engine),
      engine_mpi_(config.engine_mpi),
      mpiexec_(config.mpiexec),
      settings_(config.slurm) {}

std::string SlurmExecutor::tool(const char* name) const {
  return settings_.bin_dir.empty() ? std::string(name) : settings_.bin_dir + "/" + name;
}

std::string SlurmExecutor::script(const RunRequest& run) const {
  // Over ranks: granflow-engine-mpi under mpiexec in the allocation of
  // --ntasks ranks (Open MPI starts them through Slurm), stopped by SIGUSR1,
  // which mpiexec passes on to every rank and then exits with their 75.
  const bool ranks = run.ranks > 1;
  std::string engine =
      ranks ? quoted(mpiexec_) + " -n " + std::to_string(run.ranks) +
                  " --oversubscribe --bind-to none " + quoted(engine_mpi_)
            : quoted(engine_);
  for (const std::string& a : run.engine_args) engine.append(" ").append(quoted(a));
  std::ostringstream s;
  s << "#!/bin/bash\n"
    << "# granflow-server: job " << run.job_id << ", written for each submission of it to Slurm.\n"
    << "# The engine resumes from its checkpoint; stopped after a checkpoint (exit 75:\n"
    << "# Slurm's signal before the time limit, a preemption) it requeues this job,\n"
    << "# unless granflow-server asked for a cancel (cancel-requested.<Slurm job id>).\n"
    << "cd " << quoted(run.dir) << " || exit 1\n"
    << "rm -f engine.exit\n"
    << "echo \"--- granflow-server: Slurm job ${SLURM_JOB_ID}, start $((${SLURM_RESTART_COUNT:-0} "
       "+ 1)) "
       "on $(hostname)\"\n";
  if (run.memory_limit > 0) s << "ulimit -v " << (run.memory_limit >> 10) << "\n";
  if (ranks) {
    s << "export OMPI_MCA_btl_vader_single_copy_mechanism=none OMPI_MCA_mpi_yield_when_idle=1\n";
    if (::geteuid() == 0)
      s << "export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1\n";
  }
  s << engine << " --threads \"${SLURM_CPUS_PER_TASK:-" << run.threads
    << "}\" --report-file reports.bin &\n"
    << "engine=$!\n"
    << "trap 'kill -" << (ranks ? "USR1" : "TERM") << " \"$engine\" 2>/dev/null' TERM\n"
    << "while :; do\n"
    << "  wait \"$engine\"; rc=$?\n"
    << "  kill -0 \"$engine\" 2>/dev/null || break  # alive: the wait was cut short by the trap\n"
    << "done\n"
    << "if [ \"$rc\" -gt 128 ]; then echo \"signal $((rc - 128))\" > engine.exit.tmp;\n"
    << "else echo \"exit $rc\" > engine.exit.tmp; fi\n"
    << "mv engine.exit.tmp engine.exit\n"
    << "if [ \"$rc\" -eq 75 ] && [ ! -e " << cancel_marker("\"$SLURM_JOB_ID\"") << " ]; then\n"
    << "  " << quoted(tool("scontrol")) << " requeue \"$SLURM_JOB_ID\" && exit 0\n"
    << "fi\n"
    << "exit \"$rc\"\n";
  return s.str();
}

std::unique_ptr<EngineRun> SlurmExecutor::start(const RunRequest& run) {
  const std::string path = run.dir + "/engine.sbatch";
  {
    std::ofstream out(path, std::ios::trunc);
    out << script(run);
    if (!out.flush()) throw std::runtime_error("cannot write " + path);
  }
  std::vector<std::string> argv = {tool("sbatch"), "--parsable",
                                   "--job-name=granflow-" + run.job_id,
                                   "--ntasks=" + std::to_string(std::max(1, run.ranks)),
                                   "--cpus-per-task=" + std::to_string(run.threads),
                                   "--requeue",
                                   "--signal=B:TERM@" + std::to_string(settings_.signal_lead),
                                   "--output=" + run.dir + "/engine.log",
                                   "--open-mode=append",
                                   "--chdir=" + run.dir};
  if (!settings_.partition.empty()) argv.push_back("--partition=" + settings_.partition);
  if (!settings_.account.empty()) argv.push_back("--account=" + settings_.account);
  if (!settings_.qos.empty()) argv.push_back("--qos=" + settings_.qos);
  if (!settings_.time_limit.empty()) argv.push_back("--time=" + settings_.time_limit);
  argv.insert(argv.end(), settings_.extra.begin(), settings_.extra.end());
  argv.push_back(path);
  const Output o = capture(argv);
  // --parsable: "JOBID" or "JOBID;CLUSTER".
  std::string id = o.text.substr(0, o.text.find_first_of(";\n"));
  if (o.status != 0 || id.empty() || id.find_first_not_of("0123456789") != std::string::npos)
    throw ExecutorUnavailable("sbatch failed (exit " + std::to_string(o.status) +
                              "): " + o.text.substr(0, 500));
  spdlog::info("job {}: submitted to Slurm as job {}", run.job_id, id);
  return std::make_unique<SlurmRun>(id, run.dir, tool("scancel"), tool("scontrol"), settings_.poll,
                                    0, true);
}

std::unique_ptr<EngineRun> SlurmExecutor::attach(const RunRequest& run,
                                                 const std::string& external_id,
                                                 std::uint64_t report_offset) {
  if (external_id.empty()) return nullptr;
  RunEnd ignored;
  // Slurm unreachable: the run is taken to go on (its reports say so, its end
  // is asked for again at each poll).
  const auto fields = job_fields(tool("scontrol"), external_id);
  if (fields && fields->empty() && !read_exit(run.dir, ignored)) return nullptr;
  return std::make_unique<SlurmRun>(external_id, run.dir, tool("scancel"), tool("scontrol"),
                                    settings_.poll, report_offset, false);
}

}  // namespace granflow::server
