#include "engine_process.hpp"

#include <fcntl.h>
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <deque>
#include <fstream>
#include <stdexcept>

namespace granflow::server {

std::string ExitStatus::describe() const {
  if (exited) return "exit code " + std::to_string(code);
  return "signal " + std::to_string(signal) + " (" + strsignal(signal) + ")";
}

EngineProcess::EngineProcess(const std::vector<std::string>& argv, const std::string& work_dir,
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
    // The server blocks SIGTERM/SIGINT in its threads (sigwait); unblock them.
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

EngineProcess::~EngineProcess() {
  if (read_fd_ >= 0) ::close(read_fd_);
  if (pid_ > 0 && !reaped_) {
    ::kill(pid_, SIGKILL);
    int status = 0;
    while (::waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
    }
  }
}

void EngineProcess::signal(int sig) const {
  if (pid_ > 0 && !reaped_) ::kill(pid_, sig);
}

ExitStatus EngineProcess::run(const std::function<void(const v1::EngineReport&)>& on_report) {
  bool bad = false;
  {
    google::protobuf::io::FileInputStream raw(read_fd_);
    for (;;) {
      google::protobuf::io::CodedInputStream in(&raw);
      std::uint32_t size = 0;
      if (!in.ReadVarint32(&size)) break;  // end of the stream
      // A snapshot of the paper's grid is ~100 kB; refuse absurd sizes.
      if (size > (64u << 20)) {
        bad = true;
        break;
      }
      const auto limit = in.PushLimit(static_cast<int>(size));
      v1::EngineReport report;
      if (!report.ParseFromCodedStream(&in) || !in.ConsumedEntireMessage()) {
        bad = true;
        break;
      }
      in.PopLimit(limit);
      on_report(report);
    }
  }
  // A child that writes garbage cannot be trusted to finish: stop it (and a
  // child blocked on a full pipe nobody reads would never exit).
  if (bad) ::kill(pid_, SIGKILL);
  ::close(read_fd_);
  read_fd_ = -1;
  int status = 0;
  pid_t r;
  while ((r = ::waitpid(pid_, &status, 0)) < 0 && errno == EINTR) {
  }
  reaped_ = true;
  ExitStatus s;
  s.bad_report = bad;
  if (r == pid_ && WIFEXITED(status)) {
    s.exited = true;
    s.code = WEXITSTATUS(status);
  } else if (r == pid_ && WIFSIGNALED(status)) {
    s.signal = WTERMSIG(status);
  } else {
    s.exited = true;
    s.code = -1;
  }
  return s;
}

std::string tail_lines(const std::string& path, int max_lines) {
  std::ifstream in(path);
  std::deque<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    lines.push_back(line);
    if (static_cast<int>(lines.size()) > max_lines) lines.pop_front();
  }
  std::string out;
  for (const std::string& l : lines) out += l + "\n";
  return out;
}

}  // namespace granflow::server
