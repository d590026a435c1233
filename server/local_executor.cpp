#include "local_executor.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <thread>

#include "report_reader.hpp"

namespace granflow::server {
namespace {

// How a run's status reads: exited with its code, or killed by a signal.
RunEnd end_of(pid_t reaped, pid_t pid, int status) {
  RunEnd end;
  if (reaped == pid && WIFEXITED(status)) {
    end.how = RunEnd::How::exited;
    end.code = WEXITSTATUS(status);
  } else if (reaped == pid && WIFSIGNALED(status)) {
    end.how = RunEnd::How::signalled;
    end.signal = WTERMSIG(status);
  } else {
    end.how = RunEnd::How::exited;
    end.code = -1;
  }
  return end;
}

// One child process, reaped once: forked with the report pipe as its fd 3;
// or, with `report_file` (a run over MPI ranks: mpiexec passes no fd 3 to
// its ranks, and rank 0 reports), following the reports the engine appends to
// that file. `env` is added to the server's environment.
class ChildProcess final : public EngineRun {
 public:
  ChildProcess(const std::vector<std::string>& argv, const std::string& work_dir,
               const std::string& log_path, std::uint64_t memory_limit,
               std::string report_file = {}, const std::vector<std::string>& env = {})
      : report_file_(std::move(report_file)) {
    // Everything the child needs is prepared before fork: after it, in a
    // multithreaded process, only async-signal-safe calls are allowed.
    std::vector<char*> args;
    args.reserve(argv.size() + 1);
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    std::vector<std::string> env_text;
    for (char** e = environ; *e != nullptr; ++e) env_text.emplace_back(*e);
    env_text.insert(env_text.end(), env.begin(), env.end());
    std::vector<char*> envp;
    for (const std::string& e : env_text) envp.push_back(const_cast<char*>(e.c_str()));
    envp.push_back(nullptr);
    if (!report_file_.empty()) {
      std::error_code ignored;  // a file of an earlier start: this one's reports only
      std::filesystem::remove(report_file_, ignored);
    }
    const int log_fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (log_fd < 0)
      throw std::runtime_error("cannot open engine log '" + log_path + "': " + strerror(errno));
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0) {
      ::close(log_fd);
      throw std::runtime_error(std::string("pipe: ") + strerror(errno));
    }
    const pid_t parent = ::getpid();
    const pid_t pid = ::fork();
    if (pid < 0) {
      ::close(log_fd);
      ::close(fds[0]);
      ::close(fds[1]);
      throw std::runtime_error(std::string("fork: ") + strerror(errno));
    }
    if (pid == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (::getppid() != parent) ::_exit(127);  // the server died before prctl
      // The server blocks SIGTERM/SIGINT/SIGHUP in its threads (sigwait); unblock them.
      sigset_t none;
      sigemptyset(&none);
      ::sigprocmask(SIG_SETMASK, &none, nullptr);
      ::setpgid(0, 0);  // a terminal's ^C goes to the server, which decides
      if (::chdir(work_dir.c_str()) != 0) ::_exit(127);
      if (memory_limit > 0) {
        const rlimit limit{memory_limit, memory_limit};
        if (::setrlimit(RLIMIT_AS, &limit) != 0) ::_exit(127);
      }
      ::dup2(log_fd, STDOUT_FILENO);
      ::dup2(log_fd, STDERR_FILENO);
      const int null_fd = ::open("/dev/null", O_RDONLY);
      if (null_fd >= 0) ::dup2(null_fd, STDIN_FILENO);
      if (report_file_.empty()) ::dup2(fds[1], 3);  // dup2 clears FD_CLOEXEC on the copy
      ::execve(args[0], args.data(), envp.data());
      static const char msg[] = "granflow-server: exec of the engine failed\n";
      [[maybe_unused]] ssize_t w = ::write(STDERR_FILENO, msg, sizeof msg - 1);
      ::_exit(127);
    }
    ::close(log_fd);
    ::close(fds[1]);
    pid_ = pid;
    read_fd_ = fds[0];
  }

  ~ChildProcess() override {
    if (read_fd_ >= 0) ::close(read_fd_);
    if (pid_ > 0 && !reaped_) {
      ::kill(pid_, SIGKILL);
      int status = 0;
      while (::waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
      }
    }
  }

  RunEnd wait(const OnReport& on_report) override {
    if (!report_file_.empty()) return follow(on_report);
    ReportReader reader;
    char buf[1 << 16];
    for (;;) {
      const ssize_t n = ::read(read_fd_, buf, sizeof buf);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;  // the pipe closed: the child exited (or closed fd 3)
      if (!reader.feed(buf, static_cast<std::size_t>(n), on_report)) break;
    }
    consumed_ = reader.consumed();
    // A child that writes garbage cannot be trusted to finish: stop it (and a
    // child blocked on a full pipe nobody reads would never exit).
    if (reader.broken()) ::kill(pid_, SIGKILL);
    ::close(read_fd_);
    read_fd_ = -1;
    RunEnd end = reap();
    end.bad_report = reader.broken();
    return end;
  }

  RunEnd reap() {
    int status = 0;
    pid_t r;
    while ((r = ::waitpid(pid_, &status, 0)) < 0 && errno == EINTR) {
    }
    reaped_ = true;
    return end_of(r, pid_, status);
  }

  // The reports of report_file_ as they are appended, until the child has
  // exited and its last bytes are read. mpiexec signalled to stop passes the
  // signal to its ranks and exits 1 itself once they have checkpointed: the
  // engine's own word (finished, interrupted) makes that the exit 75 of a
  // stop.
  RunEnd follow(const OnReport& on_report) {
    ReportReader reader;
    std::uint64_t at = 0;
    bool interrupted = false;
    auto handle = [&](const v1::EngineReport& r, std::uint64_t consumed) {
      if (r.has_finished()) interrupted = r.finished().interrupted();
      on_report(r, consumed);
    };
    auto drain = [&] {
      const int fd = ::open(report_file_.c_str(), O_RDONLY | O_CLOEXEC);
      if (fd < 0) return;  // not written yet
      char buf[1 << 16];
      while (!reader.broken()) {
        const ssize_t n = ::pread(fd, buf, sizeof buf, static_cast<off_t>(at));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        at += static_cast<std::uint64_t>(n);
        reader.feed(buf, static_cast<std::size_t>(n), handle);
      }
      ::close(fd);
      consumed_ = reader.consumed();
    };
    RunEnd end;
    for (;;) {
      drain();
      if (reader.broken()) {
        ::kill(pid_, SIGKILL);  // garbage: the run cannot be trusted to finish
        end = reap();
        break;
      }
      int status = 0;
      const pid_t r = ::waitpid(pid_, &status, WNOHANG);
      if (r == pid_ || (r < 0 && errno != EINTR)) {
        reaped_ = true;
        drain();  // what it wrote before it ended
        end = end_of(r, pid_, status);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    end.bad_report = reader.broken();
    if (interrupted && !end.bad_report && !end.exited(0)) {
      end.how = RunEnd::How::exited;
      end.code = 75;
    }
    return end;
  }

  // mpiexec passes SIGUSR1 on to its ranks, which stop as on SIGTERM, and
  // exits with their 75.
  void stop() override { signal(report_file_.empty() ? SIGTERM : SIGUSR1); }
  void kill() override { signal(SIGKILL); }
  // A local run cannot go on without the server: detaching is killing it
  // (its checkpoint stays, and the next start resumes from it).
  void detach() override { signal(SIGKILL); }
  std::string where() const override { return "pid " + std::to_string(pid_); }
  std::string external_id() const override { return {}; }
  std::uint64_t report_offset() const override { return consumed_; }

 private:
  void signal(int sig) const {
    if (pid_ > 0 && !reaped_) ::kill(pid_, sig);
  }

  const std::string report_file_;
  pid_t pid_ = -1;
  int read_fd_ = -1;
  std::atomic<bool> reaped_{false};
  std::uint64_t consumed_ = 0;
};

}  // namespace

std::vector<std::string> engine_environment(const char* (*get)(const char*)) {
  if (get("OMP_WAIT_POLICY") != nullptr || get("GOMP_SPINCOUNT") != nullptr) return {};
  return {"GOMP_SPINCOUNT=1000"};
}

std::unique_ptr<EngineRun> LocalExecutor::start(const RunRequest& run) {
  const auto getenv = [](const char* name) -> const char* { return std::getenv(name); };
  std::vector<std::string> env = engine_environment(getenv);
  if (run.ranks > 1) {
    // granflow-engine-mpi under mpiexec, one slot per rank wherever the cores
    // are (the server's limits bound ranks x threads, not mpiexec's count of
    // cores), the shared-memory transport without its single-copy mechanism
    // (which a container's ptrace rules refuse), and as root where the server
    // runs as root (Open MPI asks for both consents).
    if (engine_mpi_.empty() || mpiexec_.empty())
      throw std::runtime_error("a run over " + std::to_string(run.ranks) +
                               " ranks, and this server has no granflow-engine-mpi or mpiexec");
    std::vector<std::string> argv = {mpiexec_, "-n", std::to_string(run.ranks), "--oversubscribe",
                                     "--bind-to", "none", engine_mpi_};
    argv.insert(argv.end(), run.engine_args.begin(), run.engine_args.end());
    argv.insert(argv.end(),
                {"--threads", std::to_string(run.threads), "--report-file", "reports.bin"});
    env.insert(env.end(), {"OMPI_MCA_btl_vader_single_copy_mechanism=none",
                           "OMPI_MCA_mpi_yield_when_idle=1"});
    if (::geteuid() == 0)
      env.insert(env.end(), {"OMPI_ALLOW_RUN_AS_ROOT=1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1"});
    return std::make_unique<ChildProcess>(argv, run.dir, run.dir + "/engine.log",
                                          run.memory_limit, run.dir + "/reports.bin", env);
  }
  std::vector<std::string> argv = {engine_};
  argv.insert(argv.end(), run.engine_args.begin(), run.engine_args.end());
  // The job's threads (--threads-per-job, or its own): without the flag the
  // engine takes every core, and concurrent jobs oversubscribe them.
  argv.insert(argv.end(), {"--threads", std::to_string(run.threads), "--report-fd", "3"});
  return std::make_unique<ChildProcess>(argv, run.dir, run.dir + "/engine.log", run.memory_limit,
                                        std::string(), env);
}

RunEnd run_to_end(const std::vector<std::string>& argv, const std::string& work_dir,
                  const std::string& log_path) {
  ChildProcess child(argv, work_dir, log_path, 0);
  return child.wait([](const v1::EngineReport&, std::uint64_t) {});
}

}  // namespace granflow::server
