// The server's journal (SQLite), request resolution and the job manager's
// watchers before it has started, without a network.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <optional>
#include <string>

#include "config.hpp"
#include "errors.hpp"
#include "job_manager.hpp"
#include "journal.hpp"
#include "resolve.hpp"

using namespace granflow;
using namespace granflow::server;

namespace {

std::string temp_db(const std::string& name) {
  const std::string dir = std::filesystem::temp_directory_path() /
                          ("granflow-journal-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/" + name + ".sqlite";
  for (const char* ext : {"", "-wal", "-shm"}) std::filesystem::remove(path + ext);
  return path;
}

JobRecord record(const std::string& id, const std::string& request_id, double created) {
  JobRecord r;
  r.job.set_id(id);
  r.job.set_request_id(request_id);
  r.job.set_state(v1::QUEUED);
  r.job.set_created(created);
  r.request = "request of " + id;
  r.scene_json = "{}";
  return r;
}

}  // namespace

TEST(Journal, RequestIdMakesSubmissionIdempotent) {
  Journal j(temp_db("idempotent"));
  bool inserted = false;
  j.insert(record("a", "req", 1.0), &inserted);
  EXPECT_TRUE(inserted);
  const JobRecord again = j.insert(record("b", "req", 2.0), &inserted);
  EXPECT_FALSE(inserted);
  EXPECT_EQ(again.job.id(), "a");
  EXPECT_FALSE(j.find("b").has_value());
  // Empty request ids never collide.
  j.insert(record("c", "", 3.0), &inserted);
  EXPECT_TRUE(inserted);
  j.insert(record("d", "", 4.0), &inserted);
  EXPECT_TRUE(inserted);
}

TEST(Journal, TerminalStatesNeverChange) {
  Journal j(temp_db("terminal"));
  bool inserted = false;
  JobRecord r = j.insert(record("a", "", 1.0), &inserted);
  r.job.set_state(v1::RUNNING);
  ASSERT_TRUE(j.transition(r.job, "started"));
  r.job.set_state(v1::SUCCEEDED);
  r.job.set_result_sha256("abc");
  ASSERT_TRUE(j.transition(r.job, "done"));
  for (v1::JobState s : {v1::RUNNING, v1::FAILED, v1::CANCELLED, v1::QUEUED}) {
    v1::Job changed = r.job;
    changed.set_state(s);
    changed.set_error("late");
    EXPECT_FALSE(j.transition(changed, "late")) << state_name(s);
  }
  const JobRecord stored = *j.find("a");
  EXPECT_EQ(stored.job.state(), v1::SUCCEEDED);
  EXPECT_EQ(stored.job.result_sha256(), "abc");
  EXPECT_EQ(stored.job.error(), "");
  const auto t = j.transitions("a");
  ASSERT_EQ(t.size(), 3u);  // submitted, started, done
  EXPECT_EQ(t[2].state, v1::SUCCEEDED);
}

TEST(Journal, SurvivesReopenAndPagesNewestFirst) {
  const std::string path = temp_db("reopen");
  {
    Journal j(path);
    bool inserted = false;
    for (int i = 0; i < 7; ++i) j.insert(record("job" + std::to_string(i), "", i), &inserted);
    JobRecord r = *j.find("job3");
    r.job.set_state(v1::RUNNING);
    j.transition(r.job, "started");
  }
  Journal j(path);
  EXPECT_EQ(j.find("job3")->job.state(), v1::RUNNING);
  const auto page1 = j.list({}, 0, 3);
  ASSERT_EQ(page1.size(), 3u);
  EXPECT_EQ(page1[0].job.id(), "job6");
  const auto page2 = j.list({}, page1.back().seq, 3);
  ASSERT_EQ(page2.size(), 3u);
  EXPECT_EQ(page2[0].job.id(), "job3");
  const auto page3 = j.list({}, page2.back().seq, 3);
  ASSERT_EQ(page3.size(), 1u);
  EXPECT_EQ(page3[0].job.id(), "job0");
  const auto running = j.list({v1::RUNNING}, 0, 10);
  ASSERT_EQ(running.size(), 1u);
  EXPECT_EQ(running[0].job.id(), "job3");
  EXPECT_EQ(j.count(v1::QUEUED), 6);
}

TEST(Resolve, PresetWithOverridesAndInserts) {
  Config c;
  c.threads_per_job = 2;
  v1::SubmitJobRequest req;
  req.mutable_preset()->set_name("no-insert");
  req.mutable_preset()->set_depth(5);
  req.mutable_preset()->set_duration(20);
  req.mutable_preset()->mutable_inserts()->set_count(2);
  req.mutable_preset()->mutable_inserts()->set_height(30);
  const ResolvedJob r = resolve(req, c);
  EXPECT_EQ(r.grains, 25000u);  // 1e5 x 5 / 20
  EXPECT_NE(r.scene_json.find("37.5"), std::string::npos) << r.scene_json;  // 3W/2
  EXPECT_NE(r.scene_json.find("12.5"), std::string::npos);                  // W/2
  EXPECT_EQ(r.threads, 2);
}

TEST(Resolve, ErrorsNameTheField) {
  Config c;
  c.threads_per_job = 2;
  auto code_and_message = [&](const v1::SubmitJobRequest& req) {
    try {
      resolve(req, c);
    } catch (const ServerError& e) {
      return std::make_pair(std::optional<Problem>(e.kind()), std::string(e.what()));
    }
    return std::make_pair(std::optional<Problem>(), std::string());
  };
  v1::SubmitJobRequest req;
  EXPECT_EQ(code_and_message(req).first, Problem::invalid_argument);
  req.mutable_preset()->set_name("nope");
  auto [code, msg] = code_and_message(req);
  EXPECT_EQ(code, Problem::invalid_argument);
  EXPECT_EQ(msg.rfind("preset.name: ", 0), 0u) << msg;
  req.mutable_preset()->set_name("one-insert-L15");
  req.mutable_preset()->mutable_inserts()->set_count(3);
  std::tie(code, msg) = code_and_message(req);
  EXPECT_EQ(msg.rfind("preset.inserts.x: ", 0), 0u) << msg;
  req.mutable_preset()->clear_inserts();
  req.set_threads(3);
  std::tie(code, msg) = code_and_message(req);
  EXPECT_EQ(msg.rfind("threads: ", 0), 0u) << msg;
  req.clear_threads();
  c.max_grains = 1000;
  std::tie(code, msg) = code_and_message(req);
  EXPECT_EQ(code, Problem::resource_exhausted);
  EXPECT_NE(msg.find("--max-grains"), std::string::npos) << msg;
  v1::SubmitJobRequest scene;
  scene.mutable_scene()->mutable_run()->set_time_step(-1);
  std::tie(code, msg) = code_and_message(scene);
  EXPECT_EQ(code, Problem::invalid_argument);
  EXPECT_EQ(msg.rfind("scene.run.time_step: ", 0), 0u) << msg;
}

// A server answers calls from BuildAndStart on, before JobManager::start() has
// taken the journal's unfinished jobs up (and again while it stops). A watcher
// of such a job must be told to come back (UNAVAILABLE), not given the
// journaled state and the end of the stream: a reconnecting client would
// take that for the job's last word while it still runs.
TEST(JobManager, WatchersBeforeStartComeBackForUnfinishedJobs) {
  const std::string db = temp_db("watch-before-start");
  Journal journal(db);
  bool inserted = false;
  journal.insert(record("running", "", 1.0), &inserted);
  v1::Job running = journal.find("running")->job;
  running.set_state(v1::RUNNING);
  ASSERT_TRUE(journal.transition(running, ""));
  journal.insert(record("done", "", 2.0), &inserted);
  v1::Job done = journal.find("done")->job;
  done.set_state(v1::RUNNING);
  ASSERT_TRUE(journal.transition(done, ""));
  done.set_state(v1::SUCCEEDED);
  ASSERT_TRUE(journal.transition(done, ""));

  Config config;
  config.data_dir = std::filesystem::path(db).parent_path().string();
  config.jobs_dir = config.data_dir + "/jobs";
  JobManager jobs(config, journal);  // not started
  const Identity admin{"", true, ""};
  try {
    jobs.open_watch("running", admin, 0, [] {});
    ADD_FAILURE() << "a watcher of a running job was served before the jobs were taken up";
  } catch (const ServerError& e) {
    EXPECT_EQ(e.kind(), Problem::unavailable) << e.what();
    EXPECT_NE(std::string(e.what()).find("watch again"), std::string::npos) << e.what();
  }
  // A finished job's state is all there is: sent, then the end.
  const auto watch = jobs.open_watch("done", admin, 0, [] {});
  v1::JobEvent event;
  ASSERT_EQ(watch->next(&event), JobManager::Watch::Next::event);
  EXPECT_EQ(event.job().state(), v1::SUCCEEDED);
  EXPECT_EQ(watch->next(&event), JobManager::Watch::Next::end);
  watch->close();
}
