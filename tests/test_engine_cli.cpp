// granflow-engine run as the server runs it, a child process: the report
// stream on --report-fd, checkpoints, a run killed by SIGKILL and resumed
// (its file must equal, dataset for dataset and byte for byte, that of a run
// never killed),
// SIGTERM (exit 75 and a resumable checkpoint), a reader that goes away
// (EPIPE), and checkpoints that must be refused.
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
namespace {

namespace fs = std::filesystem;
using v1::EngineReport;

// A small channel: 2W x H x B = 10 x 16 x 3, slot 3, 100 + 100 grains, a soft
// linear law with dt = 1e-3; the settling criterion is met at the first check
// (t = 0.01, step 10), then 3 time units of flow with frames every 0.1 (31
// frames, steps 10, 110, ..., 3010). With --checkpoint-interval 0.25 the
// checkpoints fall at steps 250, 500, ..., between frames. Every measurement,
// the windows short.
constexpr const char* kScene = R"({"name": "ckpt-channel", "gravity": {"y": -1},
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

std::vector<std::string> operator+(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

void expect_same_file(const std::string& a, const std::string& b) {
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
TEST_F(EngineCli, ReportStreamHoldsStartedProgressSnapshotsCheckpointsFinishedInOrder) {
  const Result r =
      run(run_args(path("a.h5")) +
          std::vector<std::string>{"--checkpoint", path("a.ckpt"), "--checkpoint-interval", "0.25",
                                   "--snapshot-fields", "solids_fraction,ux"});
  ASSERT_EQ(r.status, 0) << r.log;
  ASSERT_GE(r.reports.size(), 3u);
  const EngineReport& first = r.reports.front();
  ASSERT_TRUE(first.has_started());
  EXPECT_EQ(first.started().grains(), 200u);
  EXPECT_FALSE(first.started().resumed());
  EXPECT_DOUBLE_EQ(first.started().duration(), 3.0);
  EXPECT_DOUBLE_EQ(first.started().time_step(), 1e-3);
  EXPECT_EQ(first.started().scene_name(), "ckpt-channel");
  ASSERT_TRUE(r.reports.back().has_finished());
  EXPECT_TRUE(r.reports.back().finished().ok()) << r.reports.back().finished().error();
  EXPECT_FALSE(r.reports.back().finished().interrupted());

  std::size_t snapshots = 0, checkpoints = 0, settling = 0, flow = 0;
  std::uint64_t last_step = 0;
  bool in_flow = false;
  for (std::size_t k = 1; k + 1 < r.reports.size(); ++k) {
    const EngineReport& e = r.reports[k];
    ASSERT_FALSE(e.has_started() || e.has_finished()) << "report " << k;
    if (e.has_progress()) {
      const v1::Progress& p = e.progress();
      EXPECT_GE(p.step(), last_step) << "steps only go forward";
      last_step = p.step();
      EXPECT_EQ(p.grains(), 200u);
      EXPECT_GE(p.wall_seconds(), 0.0);
      EXPECT_GT(p.kinetic_energy(), 0.0);
      EXPECT_GE(p.max_overlap_ratio(), 0.0);
      EXPECT_LT(p.max_overlap_ratio(), 0.1);
      if (p.phase() == "settling") {
        EXPECT_FALSE(in_flow) << "settling after the flow started";
        EXPECT_EQ(p.end_time(), 0.0);
        ++settling;
      } else {
        ASSERT_EQ(p.phase(), "flow");
        in_flow = true;
        EXPECT_DOUBLE_EQ(p.end_time(), 3.0);
        EXPECT_GE(p.time(), 0.0);
        EXPECT_LE(p.time(), 3.0 + 1e-9);
        ++flow;
      }
    }
    if (e.has_snapshot()) {
      const v1::Snapshot& s = e.snapshot();
      EXPECT_EQ(s.frame(), snapshots) << "one snapshot per frame, in order";
      EXPECT_NEAR(s.time(), 0.1 * static_cast<double>(snapshots), 1e-9);
      EXPECT_EQ(s.nx(), 5u);
      EXPECT_EQ(s.ny(), 8u);
      EXPECT_EQ(s.x_edges_size(), 6);
      EXPECT_EQ(s.y_edges_size(), 9);
      EXPECT_EQ(s.part_index(), 0u);
      EXPECT_EQ(s.part_count(), 1u);
      ASSERT_EQ(s.fields_size(), 2);
      EXPECT_EQ(s.fields(0).name(), "solids_fraction");
      EXPECT_EQ(s.fields(1).name(), "ux");
      EXPECT_EQ(s.fields(1).unit(), "sqrt(g d_p)");
      for (const auto& f : s.fields()) {
        EXPECT_EQ(f.row_begin(), 0u);
        EXPECT_EQ(f.rows(), 8u);
        EXPECT_EQ(f.values_size(), 40);
      }
      ++snapshots;
    }
    if (e.has_checkpointed()) {
      ++checkpoints;
      EXPECT_EQ(e.checkpointed().step(), 250u * checkpoints);
      EXPECT_GT(e.checkpointed().bytes(), 1000u);
      EXPECT_EQ(e.checkpointed().phase(), "flow");
    }
  }
  EXPECT_GE(settling, 1u);
  EXPECT_GE(flow, 31u) << "a progress report at least every frame";
  EXPECT_EQ(snapshots, 31u);
  EXPECT_EQ(checkpoints, 12u) << "steps 250 .. 3000";
  EXPECT_TRUE(fs::exists(path("a.ckpt")));
}

// Killed by SIGKILL at step 1200 (the last checkpoint at 1000; the frames of
// steps 1010 and 1110 were written after it and must be dropped), resumed:
// the file equals that of the run never killed, every dataset and attribute
// bit for bit.
TEST_F(EngineCli, ResumedAfterSigkillEqualsTheRunNeverKilled) {
  const std::vector<std::string> ck = {"--checkpoint-interval", "0.25"};
  const Result a =
      run(run_args(path("a.h5")) + std::vector<std::string>{"--checkpoint", path("a.ckpt")} + ck);
  ASSERT_EQ(a.status, 0) << a.log;

  const std::vector<std::string> b_args =
      run_args(path("b.h5")) + std::vector<std::string>{"--checkpoint", path("b.ckpt")} + ck;
  ASSERT_NO_FATAL_FAILURE(kill_at_step(b_args, "1200"));
  ASSERT_TRUE(fs::exists(path("b.ckpt")));
  ASSERT_TRUE(fs::exists(path("b.h5")));
  // The killed run's file holds the frames up to step 1110 (12 of them).
  EXPECT_EQ(testing::dump_h5(path("b.h5")).at("/particles/all/position/step").substr(0, 6),
            "[12,]:");

  const Result b = run(b_args + std::vector<std::string>{"--resume"});
  ASSERT_EQ(b.status, 0) << b.log;
  ASSERT_TRUE(b.reports.front().has_started());
  EXPECT_TRUE(b.reports.front().started().resumed());
  EXPECT_EQ(b.reports.front().started().resumed_step(), 1000u);
  EXPECT_NE(b.log.find("resuming from"), std::string::npos) << b.log;
  expect_same_file(path("a.h5"), path("b.h5"));
}

// The scene's measure section chooses the measurements: one that measures only
// the exit region has no fields, windows, surface, escapes or bed in its
// file, computes none of them (the profile names only exit), and its
// checkpoint holds that one component's state: killed and resumed, it writes
// the same file as the run never killed. A measurement whose input is left
// out is refused, naming both.
TEST_F(EngineCli, TheSceneChoosesItsMeasurements) {
  std::string scene = kScene;
  const std::size_t at = scene.find("\"measure\"");
  scene = scene.substr(0, at) + "\"measure\": {\"exit\": {\"y1\": 4}, \"coordination\": {}}}";
  scene_ = write("exit-only.json", scene);
  const std::vector<std::string> ck = {"--checkpoint-interval", "0.25"};
  const Result a =
      run(run_args(path("a.h5")) + std::vector<std::string>{"--checkpoint", path("a.ckpt")} + ck);
  ASSERT_EQ(a.status, 0) << a.log;
  EXPECT_NE(a.log.find("seconds in measurements: exit "), std::string::npos) << a.log;
  EXPECT_EQ(a.log.find("fields averaged"), std::string::npos) << a.log;
  const auto dump = testing::dump_h5(path("a.h5"));
  EXPECT_EQ(dump.count("/observables/exit_difference/value"), 1u);
  EXPECT_EQ(dump.count("/observables/coordination_number/value"), 1u);
  EXPECT_EQ(dump.count("/observables/body_contacts_per_grain/value"), 1u);
  for (const char* absent : {"/fields/ux/value", "/observables/theta_left_deg/value",
                             "/observables/bed_height/value", "/observables/escapes_left/value"})
    EXPECT_EQ(dump.count(absent), 0u) << absent;
  for (const auto& [name, value] : dump) {
    EXPECT_NE(name.rfind("/fields", 0), 0u) << name;
    EXPECT_NE(name.rfind("/escapes", 0), 0u) << name;
  }

  const std::vector<std::string> b_args =
      run_args(path("b.h5")) + std::vector<std::string>{"--checkpoint", path("b.ckpt")} + ck;
  ASSERT_NO_FATAL_FAILURE(kill_at_step(b_args, "1200"));
  const Result b = run(b_args + std::vector<std::string>{"--resume"});
  ASSERT_EQ(b.status, 0) << b.log;
  EXPECT_NE(b.log.find("resuming from"), std::string::npos) << b.log;
  expect_same_file(path("a.h5"), path("b.h5"));

  scene = scene.substr(0, at) + "\"measure\": {\"fields\": {}, \"escapes\": {}}}";
  scene_ = write("escapes-alone.json", scene);
  const Result c = run(run_args(path("c.h5")));
  EXPECT_EQ(c.status, 2) << c.log;
  EXPECT_NE(c.log.find("measure.escapes: needs measure.free_surface too"), std::string::npos)
      << c.log;
}

// A checkpoint taken while settling (a criterion that takes several checks).
TEST_F(EngineCli, ResumedFromACheckpointWhileSettlingEqualsTheRunNeverKilled) {
  std::string scene = kScene;
  scene.replace(scene.find("1e6"), 3, "1e-3");  // settles at t = 8.9
  scene.replace(scene.find("0.01}"), 5, "0.1}");
  scene.replace(scene.find("\"duration\": 3.0"), 15, "\"duration\": 0.5");
  scene_ = write("settling.json", scene);
  const std::vector<std::string> ck = {"--checkpoint-interval", "0.3"};
  const Result a =
      run(run_args(path("a.h5")) + std::vector<std::string>{"--checkpoint", path("a.ckpt")} + ck);
  ASSERT_EQ(a.status, 0) << a.log;
  std::uint64_t open_step = 0, settling_checkpoints = 0;
  for (const auto& e : a.reports) {
    if (e.has_progress() && e.progress().phase() == "flow" && open_step == 0)
      open_step = e.progress().step();
    if (e.has_checkpointed() && e.checkpointed().phase() == "settling") ++settling_checkpoints;
  }
  ASSERT_GE(settling_checkpoints, 2u) << "the scene should settle over several checkpoints";

  const std::vector<std::string> b_args =
      run_args(path("b.h5")) + std::vector<std::string>{"--checkpoint", path("b.ckpt")} + ck;
  int fd = -1;
  const pid_t pid =
      start(b_args + std::vector<std::string>{"--debug-stop-at-step", "700"}, &fd, true);
  int st = 0;
  ASSERT_EQ(::waitpid(pid, &st, WUNTRACED), pid);
  ASSERT_TRUE(WIFSTOPPED(st)) << log();
  ::kill(pid, SIGKILL);
  wait_status(pid);
  EXPECT_FALSE(fs::exists(path("b.h5"))) << "no output file before the flow";
  const Result b = run(b_args + std::vector<std::string>{"--resume"});
  ASSERT_EQ(b.status, 0) << b.log;
  EXPECT_EQ(b.reports.front().started().resumed_step(), 600u);
  expect_same_file(path("a.h5"), path("b.h5"));
}

// SIGTERM: a checkpoint at the first step after it that rebuilt the
// neighbour lists, finished{interrupted}, exit 75; the checkpoint resumes to
// the end, and the file equals that of the run never stopped.
TEST_F(EngineCli, SigtermCheckpointsAndExits75AndTheCheckpointResumes) {
  const Result a = run(run_args(path("a.h5")));
  ASSERT_EQ(a.status, 0) << a.log;

  const std::vector<std::string> args =
      run_args(path("b.h5")) + std::vector<std::string>{"--checkpoint",         path("b.ckpt"),
                                                        "--report-fd",          "3",
                                                        "--debug-stop-at-step", "1500"};
  int fd = -1;
  const pid_t pid = start(args, &fd);
  int st = 0;
  ASSERT_EQ(::waitpid(pid, &st, WUNTRACED), pid);
  ASSERT_TRUE(WIFSTOPPED(st)) << log();
  ::kill(pid, SIGTERM);  // delivered when it continues
  ::kill(pid, SIGCONT);
  const std::vector<EngineReport> reports = read_reports(fd);
  ::close(fd);
  ASSERT_EQ(wait_status(pid), 75) << log();
  ASSERT_GE(reports.size(), 3u);
  const EngineReport& last = reports.back();
  ASSERT_TRUE(last.has_finished());
  EXPECT_TRUE(last.finished().interrupted());
  EXPECT_FALSE(last.finished().ok());
  const EngineReport& before = reports[reports.size() - 2];
  ASSERT_TRUE(before.has_checkpointed()) << "the checkpoint comes before finished";
  const std::uint64_t stopped = before.checkpointed().step();
  EXPECT_GE(stopped, 1500u);
  EXPECT_LT(stopped, 1700u) << "the lists are rebuilt every few tens of steps here";
  EXPECT_TRUE(fs::exists(path("b.ckpt")));

  const Result b = run(run_args(path("b.h5")) +
                       std::vector<std::string>{"--checkpoint", path("b.ckpt"), "--resume"});
  ASSERT_EQ(b.status, 0) << b.log;
  EXPECT_EQ(b.reports.front().started().resumed_step(), stopped);
  expect_same_file(path("a.h5"), path("b.h5"));
}

// --partial-summary: after each checkpoint of the flow, the summary of the
// output so far. Stopped at step 1200 (the last checkpoint at 1000), it holds
// the 10 frames of steps 10 to 910, each the same bytes as in the whole run's
// file, the windows closed by then, no grains' data; resumed to the end, it is
// gone and the result is that of a run without it.
TEST_F(EngineCli, PartialSummaryFollowsTheCheckpointsAndGoesWhenTheRunEnds) {
  const std::vector<std::string> ck = {"--checkpoint-interval", "0.25"};
  const Result a =
      run(run_args(path("a.h5")) + std::vector<std::string>{"--checkpoint", path("a.ckpt")} + ck);
  ASSERT_EQ(a.status, 0) << a.log;
  const std::string partial = path("b.partial.h5");
  const std::vector<std::string> b_args =
      run_args(path("b.h5")) + ck +
      std::vector<std::string>{"--checkpoint", path("b.ckpt"), "--partial-summary", partial};
  ASSERT_NO_FATAL_FAILURE(kill_at_step(b_args, "1200"));
  ASSERT_TRUE(fs::exists(partial)) << log();
  EXPECT_FALSE(fs::exists(partial + ".tmp"));
  EXPECT_NE(log().find("partial summary " + partial + " at flow t"), std::string::npos) << log();
  const auto whole = testing::dump_h5(path("a.h5")), part = testing::dump_h5(partial);
  EXPECT_EQ(part.count("/particles/all/position/value"), 0u);
  EXPECT_TRUE(std::any_of(part.begin(), part.end(),
                          [](const auto& kv) { return kv.first.ends_with("@summary_of"); }));
  // The data after the shape: the partial's frames are the whole run's first.
  auto data = [](const std::string& v) { return v.substr(v.find(':') + 1); };
  for (const char* name :
       {"/fields/count_large/value", "/fields/ux/value", "/fields/count_large/time"}) {
    ASSERT_EQ(part.count(name), 1u) << name;
    EXPECT_EQ(part.at(name).substr(0, 4), "[10,") << name;
    EXPECT_EQ(whole.at(name).substr(0, 4), "[31,") << name;
    const std::string p = data(part.at(name));
    EXPECT_EQ(data(whole.at(name)).substr(0, p.size()), p) << name;
  }
  const std::string windows = part.at("/fields_average/count_large/mean");
  EXPECT_EQ(windows.substr(0, 3), "[2,")
      << "the windows [0, 0.45) and [0.45, 0.9) closed by t = 0.99";
  EXPECT_EQ(data(whole.at("/fields_average/count_large/mean")).substr(0, data(windows).size()),
            data(windows));

  const Result b = run(b_args + std::vector<std::string>{"--resume"});
  ASSERT_EQ(b.status, 0) << b.log;
  EXPECT_FALSE(fs::exists(partial)) << "the run's end removes it";
  expect_same_file(path("a.h5"), path("b.h5"));
}

// --report-file (the Slurm executor's stream, on a shared filesystem): the
// same reports, appended; a second run (a requeue resuming) goes on after the
// last whole report of the first, a report cut short at the end (a node that
// died mid-write) cut off.
TEST_F(EngineCli, ReportFileAppendsWholeReportsAcrossRunsAndCutsAShortTail) {
  const std::string file = path("reports.bin");
  const std::vector<std::string> first =
      run_args(path("b.h5")) + std::vector<std::string>{"--checkpoint",         path("b.ckpt"),
                                                        "--report-file",        file,
                                                        "--debug-stop-at-step", "1500"};
  int unused = -1;
  pid_t pid = start(first, &unused, /*close_reports=*/true);
  int st = 0;
  ASSERT_EQ(::waitpid(pid, &st, WUNTRACED), pid);
  ASSERT_TRUE(WIFSTOPPED(st)) << log();
  ::kill(pid, SIGTERM);
  ::kill(pid, SIGCONT);
  ASSERT_EQ(wait_status(pid), 75) << log();
  auto read_file = [&] {
    const int fd = ::open(file.c_str(), O_RDONLY);
    EXPECT_GE(fd, 0);
    std::vector<EngineReport> reports = read_reports(fd);
    ::close(fd);
    return reports;
  };
  const std::vector<EngineReport> one = read_file();
  ASSERT_GE(one.size(), 3u);
  EXPECT_TRUE(one.front().has_started());
  ASSERT_TRUE(one.back().has_finished());
  EXPECT_TRUE(one.back().finished().interrupted());
  const auto whole = fs::file_size(file);
  {
    // The first bytes of a report: its size says 200 bytes, 3 follow.
    std::ofstream out(file, std::ios::app | std::ios::binary);
    out.write("\xc8\x01\x0a\x02\x08", 5);
  }
  pid = start(run_args(path("b.h5")) + std::vector<std::string>{"--checkpoint", path("b.ckpt"),
                                                                "--resume", "--report-file", file},
              &unused, /*close_reports=*/true);
  ASSERT_EQ(wait_status(pid), 0) << log();
  EXPECT_NE(log().find("report cut short; cut off"), std::string::npos) << log();
  const std::vector<EngineReport> both = read_file();
  ASSERT_GT(both.size(), one.size() + 2);
  for (std::size_t k = 0; k < one.size(); ++k)
    EXPECT_EQ(both[k].SerializeAsString(), one[k].SerializeAsString()) << "report " << k;
  const EngineReport& resumed = both[one.size()];
  ASSERT_TRUE(resumed.has_started()) << "the second run's reports follow the first's whole ones";
  EXPECT_TRUE(resumed.started().resumed());
  EXPECT_GE(resumed.started().resumed_step(), 1500u);
  ASSERT_TRUE(both.back().has_finished());
  EXPECT_TRUE(both.back().finished().ok());
  EXPECT_GT(fs::file_size(file), whole);
}

// The server died: the read end of the report pipe is closed. The run must
// not die of SIGPIPE; it finishes and writes its file.
TEST_F(EngineCli, ReaderGoneDoesNotStopTheRun) {
  int fd = -1;
  const pid_t pid = start(run_args(path("a.h5")) + std::vector<std::string>{"--report-fd", "3"},
                          &fd, /*close_reports=*/true);
  ASSERT_EQ(wait_status(pid), 0) << log();
  EXPECT_NE(log().find("reports stopped"), std::string::npos) << log();
  EXPECT_EQ(testing::dump_h5(path("a.h5")).at("/particles/all/position/step").substr(0, 6),
            "[31,]:");
}

TEST_F(EngineCli, BadCheckpointsAreRefused) {
  const std::vector<std::string> ck = {"--checkpoint", path("c.ckpt"), "--checkpoint-interval",
                                       "0.25"};
  ASSERT_EQ(run(run_args(path("a.h5")) + ck).status, 0);
  std::string good;
  {
    std::ifstream in(path("c.ckpt"), std::ios::binary);
    good.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  auto resume_with = [&](const std::string& bytes, const std::string& scene) {
    std::ofstream(path("c.ckpt"), std::ios::binary | std::ios::trunc) << bytes;
    std::vector<std::string> args =
        run_args(path("a.h5")) + ck + std::vector<std::string>{"--resume"};
    args[1] = scene;
    return run(args);
  };
  // Truncated.
  Result r = resume_with(good.substr(0, good.size() / 2), scene_);
  EXPECT_EQ(r.status, 1) << r.log;
  EXPECT_NE(r.log.find("truncated"), std::string::npos) << r.log;
  ASSERT_TRUE(r.reports.back().has_finished());
  EXPECT_FALSE(r.reports.back().finished().ok());
  EXPECT_NE(r.reports.back().finished().error().find("truncated"), std::string::npos);
  // Corrupt.
  std::string bad = good;
  bad[bad.size() / 2] ^= 0x10;
  r = resume_with(bad, scene_);
  EXPECT_EQ(r.status, 1) << r.log;
  EXPECT_NE(r.log.find("corrupt"), std::string::npos) << r.log;
  // Not a checkpoint.
  r = resume_with("not a checkpoint", scene_);
  EXPECT_EQ(r.status, 1) << r.log;
  EXPECT_NE(r.log.find("not a granflow checkpoint"), std::string::npos) << r.log;
  // Another scene (another seed): exit 2, both scenes named.
  std::string other = kScene;
  other.replace(other.find("\"seed\": \"3\""), 11, "\"seed\": \"4\"");
  r = resume_with(good, write("other.json", other));
  EXPECT_EQ(r.status, 2) << r.log;
  EXPECT_NE(r.log.find("another scene"), std::string::npos) << r.log;
  // Other measurements than the checkpoint's (another bin size): another
  // scene, exit 2.
  std::string rebinned = kScene;
  rebinned.replace(rebinned.find("\"bin_size\": 2"), 13, "\"bin_size\": 1");
  r = resume_with(good, write("rebinned.json", rebinned));
  EXPECT_EQ(r.status, 2) << r.log;
  EXPECT_NE(r.log.find("another scene"), std::string::npos) << r.log;
  // The measurement flags of earlier engines: exit 2, saying where they went.
  r = run(run_args(path("a.h5")) + std::vector<std::string>{"--bin-size", "1"});
  EXPECT_EQ(r.status, 2) << r.log;
  EXPECT_NE(r.log.find("measure.fields.bin_size"), std::string::npos) << r.log;
}

// A run that goes bad: the same channel at time_step 0.011 with
// time_step_fraction 1, which lets through a step 1.42 times the integrator's
// stability limit 0.00777 for small-small contacts (k_n = 2000, gamma_n = 20:
// 2 / pi x t_s, t_s = 0.0122). The grains meet in the flow's first second
// and the contacts blow up; the health check at flow step 100 stops the
// run: exit 3, the diagnostic on stderr and in finished {ok = false, error,
// health} naming the step, the quantity and the grains. At the guard's
// default fraction the same step is refused as a bad scene (exit 2).
TEST_F(EngineCli, RunGoneBadExits3WithTheDiagnosticInFinished) {
  std::string bad = kScene;
  bad.replace(bad.find("\"time_step\": 0.001"), 18,
              "\"time_step\": 0.011, \"time_step_fraction\": 1");
  bad.replace(bad.find("\"duration\": 3.0"), 15, "\"duration\": 20.0");
  std::vector<std::string> args = run_args(path("a.h5"));
  args[1] = write("bad.json", bad);
  const Result r = run(args);
  EXPECT_EQ(r.status, 3) << r.log;
  ASSERT_FALSE(r.reports.empty());
  ASSERT_TRUE(r.reports.back().has_finished()) << r.log;
  const v1::EngineFinished& f = r.reports.back().finished();
  EXPECT_FALSE(f.ok());
  EXPECT_FALSE(f.interrupted());
  ASSERT_TRUE(f.has_health());
  const v1::HealthFailure& h = f.health();
  EXPECT_EQ(h.step() % 100, 0u);
  EXPECT_GT(h.step(), 0u);
  EXPECT_TRUE(h.quantity() == "overlap" || h.quantity() == "energy" || h.quantity() == "non-finite")
      << h.quantity();
  EXPECT_GT(h.grains_size(), 0);
  if (h.quantity() != "non-finite") {
    EXPECT_GT(h.value(), h.bound());
  }
  const std::string step = "at step " + std::to_string(h.step());
  EXPECT_NE(f.error().find("the run went bad " + step), std::string::npos) << f.error();
  EXPECT_NE(f.error().find(h.quantity() + ": "), std::string::npos) << f.error();
  EXPECT_NE(f.error().find("small-small"), std::string::npos) << f.error();
  EXPECT_NE(f.error().find(std::to_string(h.grains(0))), std::string::npos) << f.error();
  EXPECT_NE(r.log.find("error in scene " + args[1] + ": " + f.error()), std::string::npos)
      << "the same diagnostic on stderr:\n" << r.log;
  EXPECT_NE(r.log.find("the run will go bad"), std::string::npos) << "the guard's warning";
  // The frames written before it went bad are in the file.
  EXPECT_EQ(testing::dump_h5(path("a.h5")).count("/particles/all/position/value"), 1u);

  bad.replace(bad.find(", \"time_step_fraction\": 1"), 25, "");
  args[1] = write("refused.json", bad);
  const Result refused = run(args);
  EXPECT_EQ(refused.status, 2) << refused.log;
  EXPECT_NE(refused.log.find("run.time_step"), std::string::npos) << refused.log;
}

TEST_F(EngineCli, UsageErrorsExit2) {
  Result r = run(run_args(path("a.h5")) + std::vector<std::string>{"--snapshot-fields", "ux,nope"});
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.log.find("'nope'"), std::string::npos) << r.log;
  EXPECT_NE(r.log.find("solids_fraction"), std::string::npos) << "the known names are listed";
  r = run(run_args(path("a.h5")) + std::vector<std::string>{"--resume"});
  EXPECT_EQ(r.status, 2) << r.log;
  r = run(run_args(path("a.h5")) + std::vector<std::string>{"--checkpoint-interval", "1"});
  EXPECT_EQ(r.status, 2) << r.log;
  r = run(run_args(path("a.h5")) + std::vector<std::string>{"--partial-summary", path("p.h5")});
  EXPECT_EQ(r.status, 2) << r.log;
  EXPECT_NE(r.log.find("--partial-summary need --checkpoint"), std::string::npos) << r.log;
  r = run(run_args(path("a.h5")) + std::vector<std::string>{"--checkpoint", path("c.ckpt"),
                                                            "--partial-summary", path("a.h5")});
  EXPECT_EQ(r.status, 2) << r.log;
  EXPECT_NE(r.log.find("--partial-summary: the same path as -o"), std::string::npos) << r.log;
  r = run(run_args(path("a.h5")) + std::vector<std::string>{"--report-fd", "77"});
  EXPECT_EQ(r.status, 2) << r.log;
  // --resume without a checkpoint file starts afresh, and says so.
  r = run(run_args(path("a.h5")) +
          std::vector<std::string>{"--checkpoint", path("none.ckpt"), "--resume"});
  EXPECT_EQ(r.status, 0) << r.log;
  EXPECT_NE(r.log.find("starting afresh"), std::string::npos) << r.log;
  EXPECT_FALSE(r.reports.front().started().resumed());
}

}  // namespace
}  // namespace granflow
