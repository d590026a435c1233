// granflow-engine run as the server runs it, a child process: the report
// stream on --report-fd, checkpoints, a run killed by SIGKILL and resumed
// (its file must equal, dataset for dataset and byte for byte, that of a run
// never killed),
// SIGTERM (exit 75 and a resumable checkpoint), a reader that goes away
// (EPIPE). The refusals are test_engine_cli_errors.cpp's.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <string>
#include <vector>

#include "engine_cli_fixture.hpp"

namespace granflow {
namespace {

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

}  // namespace
}  // namespace granflow
