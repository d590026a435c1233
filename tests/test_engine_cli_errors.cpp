// granflow-engine run refusing what it must: checkpoints that are damaged,
// foreign or of another scene, a run that goes bad (exit 3 with the health
// check's diagnostic in its finished report), and bad flags (exit 2).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <string>
#include <vector>

#include "engine_cli_fixture.hpp"

namespace granflow {
namespace {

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
      << "the same diagnostic on stderr:\n"
      << r.log;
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
