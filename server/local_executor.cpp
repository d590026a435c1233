#include "local_executor.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "report_reader.hpp"

namespace granflow::server {
namespace {

// One child process: forked with the report pipe as its fd 3, reaped once.
class ChildProcess final : public EngineRun {
 public:
  ChildProcess(const std::vector<std::string>& argv, const std::string& work_dir,
               const std::string& log_path, std::uint64_t memory_limit) {
    // Everything the child needs is prepared before fork: after it, in a
    // multithreaded process, only async-signal-safe calls are allowed.
    std::vector<char*> args;
    args.reserve(argv.size() + 1);
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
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
      ::dup2(fds[1], 3);  // dup2 clears FD_CLOEXEC on the copy
      ::execv(args[0], args.data());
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
    RunEnd end;
    if (r == pid_ && WIFEXITED(status)) {
      end.how = RunEnd::How::exited;
      end.code = WEXITSTATUS(status);
    } else if (r == pid_ && WIFSIGNALED(status)) {
      end.how = RunEnd::How::signalled;
      end.signal = WTERMSIG(status);
    } else {
      end.how = RunEnd::How::exited;
      end.code = -1;
    }
    return end;
  }

  void stop() override { signal(SIGTERM); }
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

  pid_t pid_ = -1;
  int read_fd_ = -1;
  std::atomic<bool> reaped_{false};
  std::uint64_t consumed_ = 0;
};

}  // namespace

std::unique_ptr<EngineRun> LocalExecutor::start(const RunRequest& run) {
  std::vector<std::string> argv = {engine_};
  argv.insert(argv.end(), run.engine_args.begin(), run.engine_args.end());
  // The job's threads (--threads-per-job, or its own): without the flag the
  // engine takes every core, and concurrent jobs oversubscribe them.
  argv.insert(argv.end(), {"--threads", std::to_string(run.threads), "--report-fd", "3"});
  return std::make_unique<ChildProcess>(argv, run.dir, run.dir + "/engine.log", run.memory_limit);
}

RunEnd run_to_end(const std::vector<std::string>& argv, const std::string& work_dir,
                  const std::string& log_path) {
  ChildProcess child(argv, work_dir, log_path, 0);
  return child.wait([](const v1::EngineReport&, std::uint64_t) {});
}

}  // namespace granflow::server
