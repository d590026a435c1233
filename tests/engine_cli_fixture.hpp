// What the tests of granflow-engine as a child process share: a small
// channel scene, the EngineCli fixture (its directory, starting the engine
// with its reports on fd 3, reading them, killing it at a step, running it to
// its end) and the comparison of two result files.
#pragma once

#include <fcntl.h>
#include <google/protobuf/io/zero_copy_stream_impl.h>
#include <google/protobuf/util/delimited_message_util.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "granflow/v1/engine_report.pb.h"
#include "h5_dump.hpp"

#ifndef GRANFLOW_ENGINE_EXE
#error "GRANFLOW_ENGINE_EXE must name the granflow-engine binary"
#endif

namespace granflow {

namespace fs = std::filesystem;
using v1::EngineReport;

// A small channel: 2W x H x B = 10 x 16 x 3, slot 3, 100 + 100 grains, a soft
// linear law with dt = 1e-3; the settling criterion is met at the first check
// (t = 0.01, step 10), then 3 time units of flow with frames every 0.1 (31
// frames, steps 10, 110, ..., 3010). With --checkpoint-interval 0.25 the
// checkpoints fall at steps 250, 500, ..., between frames. Every measurement,
// the windows short.
inline constexpr const char* kScene = R"({"name": "ckpt-channel", "gravity": {"y": -1},
 "species": [{"name": "large", "diameter": 1}, {"name": "small", "diameter": 0.5}],
 "contacts": {"default_law": {"linear": {"k_n": 2000, "gamma_n": 20, "mu": 0.5}}},
 "run": {"time_step": 0.001, "duration": 3.0, "output_interval": 0.1},
 "channel": {"width": 10, "height": 16, "depth": 3, "slot_width": 3,
   "counts": [{"species": "large", "count": "100"}, {"species": "small", "count": "100"}],
   "seed": "3", "settle_kinetic_energy": 1e6, "settle_check_interval": 0.01},
 "measure": {"fields": {"bin_size": 2}, "averages": {"window": 0.45}, "exit": {},
   "free_surface": {}, "escapes": {}, "bed": {}}})";

struct Result {
  int status = -1;  // exit code, or 128 + signal
  std::vector<EngineReport> reports;
  std::string log;  // stdout and stderr
};

class EngineCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("granflow_cli_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    scene_ = write("scene.json", kScene);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string write(const std::string& name, const std::string& text) const {
    std::ofstream(path(name)) << text;
    return path(name);
  }

  // The flags every run here uses: one thread, the measurements small.
  std::vector<std::string> run_args(const std::string& out) const {
    return {"run", scene_, "-o", out, "--threads", "1"};
  }

  // Starts the engine with args, its reports on fd 3 (a pipe whose read end
  // is returned in *reports_fd, or closed at once with close_reports), its
  // output into log.
  pid_t start(const std::vector<std::string>& args, int* reports_fd, bool close_reports = false) {
    int p[2];
    EXPECT_EQ(::pipe(p), 0);
    const std::string log = path("log.txt");
    const pid_t pid = ::fork();
    if (pid == 0) {
      const int w = ::fcntl(p[1], F_DUPFD, 10);  // out of the way of fd 3
      ::close(p[0]), ::close(p[1]);
      ::dup2(w, 3);
      ::close(w);
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      ::dup2(fd, 1), ::dup2(fd, 2);
      std::vector<char*> argv{const_cast<char*>(GRANFLOW_ENGINE_EXE)};
      for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      ::execv(GRANFLOW_ENGINE_EXE, argv.data());
      ::_exit(127);
    }
    ::close(p[1]);
    if (close_reports) {
      ::close(p[0]);
      *reports_fd = -1;
    } else {
      *reports_fd = p[0];
    }
    return pid;
  }

  // Reads reports until EOF (or, with stop, until stop(report) says so).
  static std::vector<EngineReport> read_reports(
      int fd, const std::function<bool(const EngineReport&)>& stop = {}) {
    std::vector<EngineReport> out;
    google::protobuf::io::FileInputStream in(fd);
    for (;;) {
      EngineReport r;
      bool clean_eof = false;
      if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&r, &in, &clean_eof)) {
        EXPECT_TRUE(clean_eof) << "a report that does not parse";
        break;
      }
      out.push_back(r);
      if (stop && stop(r)) break;
    }
    return out;
  }

  // Runs the engine with args until it stops itself after `step`
  // (--debug-stop-at-step), then kills it with SIGKILL.
  void kill_at_step(const std::vector<std::string>& args, const char* step) {
    std::vector<std::string> stopping = args;
    stopping.insert(stopping.end(), {"--debug-stop-at-step", step});
    int fd = -1;
    const pid_t pid = start(stopping, &fd, /*close_reports=*/true);
    int st = 0;
    ASSERT_EQ(::waitpid(pid, &st, WUNTRACED), pid);
    ASSERT_TRUE(WIFSTOPPED(st)) << "the engine should stop itself at step " << step << "\n"
                                << log();
    ::kill(pid, SIGKILL);
    ASSERT_EQ(wait_status(pid), 128 + SIGKILL);
  }

  static int wait_status(pid_t pid) {
    int st = 0;
    ::waitpid(pid, &st, 0);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  }

  std::string log() const {
    std::ifstream in(path("log.txt"));
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

  // Runs the engine to its end with reports on fd 3.
  Result run(std::vector<std::string> args) {
    if (std::find(args.begin(), args.end(), "--report-fd") == args.end())
      args.insert(args.end(), {"--report-fd", "3"});
    int fd = -1;
    fs::remove(path("log.txt"));
    const pid_t pid = start(args, &fd);
    Result r;
    r.reports = read_reports(fd);
    ::close(fd);
    r.status = wait_status(pid);
    r.log = log();
    return r;
  }

  fs::path dir_;
  std::string scene_;
};

inline std::vector<std::string> operator+(std::vector<std::string> a,
                                          const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

inline void expect_same_file(const std::string& a, const std::string& b) {
  const auto da = testing::dump_h5(a), db = testing::dump_h5(b);
  ASSERT_GT(da.size(), 100u) << a;
  const std::vector<std::string> diff = testing::differences(da, db);
  std::string list;
  for (std::size_t k = 0; k < diff.size() && k < 10; ++k) list += "\n  " + diff[k];
  EXPECT_TRUE(diff.empty()) << diff.size() << " datasets or attributes differ:" << list;
  // And the bytes: a run's file is rewritten object by object when it ends
  // (granflow/h5_copy.hpp), so the same content is the same file.
  auto bytes = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  };
  EXPECT_TRUE(bytes(a) == bytes(b)) << a << " and " << b << " hold the same data in other bytes";
}

// The run the others are compared with: never stopped, checkpoints every 0.25.

}  // namespace granflow
