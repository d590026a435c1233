// Studies in the client (client/study.hpp): the command line, the requests a
// study submits (their ids must stay what earlier submits used, or a study
// submitted again would be refused), which jobs belong to it, its time left,
// and the study.json a fetch writes.
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "args.hpp"
#include "study.hpp"

namespace granflow::client {
namespace {

using google::protobuf::util::MessageDifferencer;

std::string refusal(std::vector<std::string> args) {
  try {
    parse_command_line(args);
  } catch (const UsageError& e) {
    return e.what();
  }
  return "(accepted)";
}

StudyPlan plan_of(const std::vector<std::string>& args) {
  const Invocation inv = parse_command_line(args);
  StudyPlan plan;
  plan.name = inv.study_name;
  plan.presets = inv.study_presets;
  plan.seeds = inv.study_seeds;
  plan.common = inv.submit;
  return plan;
}

// Built by appending: GCC 12's -Wrestrict misfires on "j" + std::to_string(n).
std::string joined(std::string a, const std::string& b, const std::string& c = "") {
  return a.append(b).append(c);
}

v1::Job job(const std::string& request_id, v1::JobState state, double created,
            std::uint64_t grains = 1000) {
  v1::Job j;
  j.set_id(joined("j", std::to_string(static_cast<int>(created))));
  j.set_request_id(request_id);
  j.set_state(state);
  j.set_created(created);
  j.set_grains(grains);
  return j;
}

TEST(StudyArgs, SubmitWatchStatusFetch) {
  const Invocation s = parse_command_line(
      {"study", "submit", "paper", "--depth", "5", "--duration", "600", "--seeds", "1,2"});
  EXPECT_EQ(s.command, Command::kStudy);
  EXPECT_EQ(s.study_action, StudyAction::kSubmit);
  EXPECT_EQ(s.study_name, "paper");
  EXPECT_EQ(s.study_seeds, (std::vector<std::uint64_t>{1, 2}));
  EXPECT_TRUE(s.study_presets.empty());
  EXPECT_EQ(s.submit.preset().depth(), 5.0);
  EXPECT_EQ(s.submit.preset().duration(), 600.0);
  EXPECT_TRUE(s.submit.preset().name().empty());

  const Invocation p = parse_command_line(
      {"study", "submit", "x", "--presets", "no-insert,two-inserts-L15", "--threads", "1"});
  EXPECT_EQ(p.study_presets, (std::vector<std::string>{"no-insert", "two-inserts-L15"}));
  EXPECT_EQ(p.submit.threads(), 1u);
  const Invocation f = parse_command_line({"study", "fetch", "x", "-o", "dir", "--full"});
  EXPECT_EQ(f.study_action, StudyAction::kFetch);
  EXPECT_EQ(f.output_path, "dir");
  EXPECT_TRUE(f.study_full);
  EXPECT_EQ(parse_command_line({"study", "watch", "x"}).study_action, StudyAction::kWatch);
  EXPECT_EQ(parse_command_line({"study", "status", "x"}).study_action, StudyAction::kStatus);
  const Invocation sc =
      parse_command_line({"study", "submit", "x", "--scene", "a.json", "--scene=b.json"});
  EXPECT_EQ(sc.study_scene_paths, (std::vector<std::string>{"a.json", "b.json"}));
}

TEST(StudyArgs, Refusals) {
  EXPECT_EQ(refusal({"study"}), "study: missing the action (submit, watch, status or fetch)");
  EXPECT_EQ(refusal({"study", "go", "x"}),
            "study: unknown action 'go' (submit, watch, status or fetch)");
  EXPECT_EQ(refusal({"study", "submit"}), "study submit: missing the study's NAME");
  EXPECT_EQ(refusal({"study", "watch", "x", "y"}), "study watch: unexpected argument 'y'");
  EXPECT_EQ(refusal({"study", "watch", "x", "--depth", "3"}), "--depth: only with 'study submit'");
  EXPECT_EQ(refusal({"study", "status", "x", "--seeds", "1"}), "--seeds: only with 'study submit'");
  EXPECT_EQ(refusal({"study", "fetch", "x", "-o", "d", "--threads", "2"}),
            "--threads: only with 'study submit'");
  EXPECT_EQ(refusal({"study", "fetch", "x"}), "study fetch: missing -o DIR");
  EXPECT_EQ(refusal({"study", "status", "x", "-o", "d"}), "-o: only with 'study fetch'");
  EXPECT_EQ(refusal({"study", "watch", "x", "--full"}), "--full: only with 'study fetch'");
  EXPECT_EQ(refusal({"study", "submit", "x", "--scene", "a.json", "--presets", "no-insert"}),
            "--scene: give --presets or --scene files, not both");
  EXPECT_EQ(refusal({"study", "submit", "x", "--scene", "a.json", "--depth", "3"}),
            "--depth: only with presets; a scene file says this itself");
  EXPECT_EQ(refusal({"study", "submit", "x", "--seeds", "1,x"}),
            "--seeds: expected a non-negative integer, got 'x' (in '1,x')");
  EXPECT_EQ(refusal({"study", "submit", "x", "--seed", "1"}), "--seed: not an option of 'study'");
  EXPECT_EQ(refusal({"study", "submit", "x", "--request-id", "r"}),
            "--request-id: not an option of 'study'");
}

// The paper's study submits the seven presets in the issue's order, and each
// request is exactly what `granflow submit` sends for that preset with the
// study's request id and label: the jobs of a study submitted job by job
// (as results/paper-B5's were, before `study submit` existed) are the study's.
TEST(StudyRequests, PaperStudyIsSevenPlainSubmits) {
  const std::vector<v1::SubmitJobRequest> r =
      study_requests(plan_of({"study", "submit", "paper", "--depth", "5", "--duration", "600"}));
  const std::vector<std::string> order = {"no-insert",      "one-insert-L15",  "two-inserts-L15",
                                          "one-insert-L30", "one-insert-L45", "two-inserts-L30",
                                          "two-inserts-L45"};
  ASSERT_EQ(r.size(), order.size());
  for (std::size_t i = 0; i < r.size(); ++i) {
    const std::string id = "study:paper:" + order[i] + ":seed-1";
    const std::string label = "study paper: " + order[i] + ", seed 1";
    EXPECT_EQ(r[i].request_id(), id);
    EXPECT_EQ(r[i].label(), label);
    const Invocation plain =
        parse_command_line({"submit", "--preset", order[i], "--depth", "5", "--duration", "600",
                            "--seed", "1", "--request-id", id, "--label", label});
    EXPECT_TRUE(MessageDifferencer::Equals(r[i], plain.submit)) << r[i].DebugString();
  }
  // The seed is always explicit (absent would be another request).
  EXPECT_TRUE(r[0].preset().has_seed());
  EXPECT_FALSE(r[0].preset().has_output_interval());
  EXPECT_FALSE(r[0].has_measure());
}

TEST(StudyRequests, SeedsPerKeyAndChecks) {
  const std::vector<v1::SubmitJobRequest> r = study_requests(
      plan_of({"study", "submit", "s", "--presets", "no-insert,two-inserts-L15", "--seeds", "2,7",
               "--snapshot-fields", "fraction_large"}));
  ASSERT_EQ(r.size(), 4u);
  EXPECT_EQ(r[0].request_id(), "study:s:no-insert:seed-2");
  EXPECT_EQ(r[1].request_id(), "study:s:no-insert:seed-7");
  EXPECT_EQ(r[3].request_id(), "study:s:two-inserts-L15:seed-7");
  EXPECT_EQ(r[3].preset().seed(), 7u);
  EXPECT_EQ(r[3].snapshot_fields(0), "fraction_large");

  auto refused = [](StudyPlan p) {
    try {
      study_requests(p);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  StudyPlan p = plan_of({"study", "submit", "s", "--seeds", "1,1"});
  EXPECT_EQ(refused(p), "seed 1 is given twice");
  p = plan_of({"study", "submit", "a:b"});
  EXPECT_EQ(refused(p), "study name 'a:b' may hold only letters, digits, '.', '_' and '-'");
  p = plan_of({"study", "submit", std::string(65, 'x')});
  EXPECT_EQ(refused(p), "study name has 65 characters; at most 64");
  p = plan_of({"study", "submit", "s", "--presets", "no-insert,no-insert"});
  EXPECT_EQ(refused(p), "'no-insert' is in the study twice");

  // Scene files: the key is the scene's name, the seed its channel's.
  StudyPlan scenes;
  scenes.name = "tiny";
  v1::Scene a;
  a.set_name("tiny-a");
  a.mutable_channel()->set_seed(3);
  v1::Scene b;
  b.set_name("tiny-b");
  b.mutable_channel();
  scenes.scenes = {a, b};
  std::vector<v1::SubmitJobRequest> s = study_requests(scenes);
  ASSERT_EQ(s.size(), 2u);
  EXPECT_EQ(s[0].request_id(), "study:tiny:tiny-a:seed-3");
  EXPECT_EQ(s[1].request_id(), "study:tiny:tiny-b:seed-1");
  EXPECT_TRUE(s[1].scene().channel().has_seed());
  scenes.seeds = {5, 6};
  s = study_requests(scenes);
  ASSERT_EQ(s.size(), 4u);
  EXPECT_EQ(s[1].scene().channel().seed(), 6u);
  EXPECT_EQ(s[1].request_id(), "study:tiny:tiny-a:seed-6");
  scenes.scenes[1].clear_channel();
  EXPECT_EQ(refused(scenes), "scene 'tiny-b' has no channel: a study measures channel flows");
  scenes.scenes[1].set_name("has space");
  EXPECT_EQ(refused(scenes),
            "scene key 'has space' may hold only letters, digits, '.', '_' and '-'");
}

TEST(StudyMembers, RequestIdsBackToKeyAndSeed) {
  const auto m = study_member("paper", "study:paper:two-inserts-L15:seed-12");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->key, "two-inserts-L15");
  EXPECT_EQ(m->seed, 12u);
  EXPECT_EQ(m->file_stem(), "two-inserts-L15-seed-12");
  EXPECT_FALSE(study_member("paper", "study:paper-B20:no-insert:seed-1"));
  EXPECT_FALSE(study_member("paper", "study:paper:no-insert:seed-"));
  EXPECT_FALSE(study_member("paper", "study:paper:no-insert:seed-1x"));
  EXPECT_FALSE(study_member("paper", "study:paper::seed-1"));
  EXPECT_FALSE(study_member("paper", "study:paper:a:b:seed-1"));
  EXPECT_FALSE(study_member("paper", "my-run-1"));

  // A job of another study or none is not one of its jobs; oldest first.
  const std::vector<StudyJob> jobs = study_jobs(
      "paper", {job("study:paper:b:seed-1", v1::QUEUED, 30), job("other", v1::RUNNING, 10),
                job("study:paper:a:seed-1", v1::RUNNING, 20),
                job("study:paper-2:a:seed-1", v1::RUNNING, 5)});
  ASSERT_EQ(jobs.size(), 2u);
  EXPECT_EQ(jobs[0].member.key, "a");
  EXPECT_EQ(jobs[1].member.key, "b");
}

// ---- parameter studies ----

std::vector<std::pair<std::string, std::string>> settings_of(const v1::SubmitJobRequest& r) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const v1::SceneSetting& s : r.settings()) out.emplace_back(s.path(), s.value());
  return out;
}

TEST(ParameterStudy, VaryListsMakeTheProductNamedByTheirValues) {
  const Invocation inv = parse_command_line(
      {"study", "submit", "cal", "--presets", "no-insert", "--set", "run.time_step=2.5e-4",
       "--vary", "contacts.default_law.linear.restitution=0.7,0.9", "--vary",
       "contacts.default_law.linear.mu=0.3,0.5,0.7"});
  ASSERT_EQ(inv.study_vary.size(), 2u);
  std::vector<VaryList> lists;
  for (const auto& v : inv.study_vary) lists.emplace_back(v.path, v.values);
  const std::vector<ParameterSet> sets = vary_sets(lists);
  ASSERT_EQ(sets.size(), 6u);
  EXPECT_EQ(sets[0].name, "restitution-0.7_mu-0.3");
  EXPECT_EQ(sets[5].name, "restitution-0.9_mu-0.7");
  StudyPlan plan = plan_of({"study", "submit", "cal", "--presets", "no-insert", "--set",
                            "run.time_step=2.5e-4"});
  plan.sets = sets;
  const std::vector<v1::SubmitJobRequest> r = study_requests(plan);
  ASSERT_EQ(r.size(), 6u);
  EXPECT_EQ(r[1].request_id(), "study:cal:no-insert@restitution-0.7_mu-0.5:seed-1");
  EXPECT_EQ(r[1].label(), "study cal: no-insert, set restitution-0.7_mu-0.5, seed 1");
  // The common setting first, then the set's, in the lists' order.
  EXPECT_EQ(settings_of(r[1]),
            (std::vector<std::pair<std::string, std::string>>{
                {"run.time_step", "2.5e-4"},
                {"contacts.default_law.linear.restitution", "0.7"},
                {"contacts.default_law.linear.mu", "0.5"}}));
  const auto m = study_member("cal", r[1].request_id());
  ASSERT_TRUE(m);
  EXPECT_EQ(m->key, "no-insert");
  EXPECT_EQ(m->set, "restitution-0.7_mu-0.5");
  EXPECT_EQ(m->file_stem(), "no-insert@restitution-0.7_mu-0.5-seed-1");
  // The same plan twice gives the same requests, byte for byte (a study
  // submitted again is the same requests).
  EXPECT_EQ(study_requests(plan)[4].SerializeAsString(), r[4].SerializeAsString());

  // Two lists ending in the same name are told apart by their whole paths;
  // values that are no study word's characters become '-'.
  const auto same_end = vary_sets({{"channel.inserts[0].height", {"15"}},
                                   {"channel.inserts[1].height", {"30", "4.5e+1"}}});
  EXPECT_EQ(same_end[1].name, "channel.inserts-0-.height-15_channel.inserts-1-.height-4.5e-1");
  EXPECT_THROW(vary_sets({{"a.b", {"1e+1", "1e-1"}}}), std::invalid_argument);  // one name twice
  EXPECT_THROW(vary_sets({{"a.b", {}}}), std::invalid_argument);
  std::vector<std::string> many(300, "1");
  for (std::size_t i = 0; i < many.size(); ++i) many[i] = std::to_string(i);
  EXPECT_THROW(vary_sets({{"a.b", many}}), std::invalid_argument);
  EXPECT_EQ(refusal({"study", "submit", "cal", "--vary", "a.b"}),
            "--vary: expected PATH=VALUE (e.g. contacts.default_law.linear.mu=0.3), got 'a.b'");
  EXPECT_EQ(refusal({"study", "submit", "cal", "--vary", "a.b=1", "--vary", "a.b=2"}),
            "--vary: 'a.b' is varied twice; give one list");
  EXPECT_EQ(refusal({"study", "status", "cal", "--vary", "a.b=1"}),
            "--vary: only with 'study submit'");
  EXPECT_EQ(refusal({"study", "status", "cal", "--set", "a.b=1"}),
            "--set: only with 'study submit'");
}

TEST(ParameterStudy, SetFilesNameTheirSets) {
  const std::vector<ParameterSet> sets = parameter_sets_from_json(R"({"sets": [
      {"name": "silbert"},
      {"name": "e0.7", "settings": {"run.time_step": 0.00025,
                                    "contacts.default_law.linear.restitution": 0.7,
                                    "contacts.default_law.linear.limit_force": true,
                                    "name": "x"}}]})");
  ASSERT_EQ(sets.size(), 2u);
  EXPECT_EQ(sets[0].name, "silbert");
  EXPECT_TRUE(sets[0].settings.empty());
  ASSERT_EQ(sets[1].settings.size(), 4u);
  // In the order of their paths, numbers in their shortest exact text.
  EXPECT_EQ(sets[1].settings[0].path(), "contacts.default_law.linear.limit_force");
  EXPECT_EQ(sets[1].settings[0].value(), "true");
  EXPECT_EQ(sets[1].settings[1].value(), "0.7");
  EXPECT_EQ(sets[1].settings[2].value(), "x");
  EXPECT_EQ(sets[1].settings[3].value(), "0.00025");
  // With --vary lists: the product.
  const auto both =
      combine_sets(sets, vary_sets({{"contacts.default_law.linear.mu", {"0.3", "0.7"}}}));
  ASSERT_EQ(both.size(), 4u);
  EXPECT_EQ(both[3].name, "e0.7_mu-0.7");
  EXPECT_EQ(both[3].settings.size(), 5u);
  auto refused = [](const std::string& json) {
    try {
      parameter_sets_from_json(json);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(refused(R"({"sets": []})"), R"(sets: give a list of {"name": ..., "settings": {...}})");
  EXPECT_EQ(refused(R"({"sets": [{"name": "a"}], "extra": 1})"),
            R"(unknown field 'extra' (the file holds "sets"))");
  EXPECT_EQ(refused(R"({"sets": [{"settings": {}}]})"), "sets[0].name: missing");
  EXPECT_EQ(refused(R"({"sets": [{"name": "a b"}]})"),
            "parameter set name 'a b' may hold only letters, digits, '.', '_' and '-'");
  EXPECT_EQ(refused(R"({"sets": [{"name": "a"}, {"name": "a"}]})"),
            "two parameter sets are named 'a'; name each set once");
  EXPECT_EQ(refused(R"({"sets": [{"name": "a", "settings": {"x": [1]}}]})"),
            "sets[0].settings.x: give a number, true/false or a string");
  EXPECT_EQ(refused(R"({"sets": [{"name": "a", "colour": 1}]})"),
            "sets[0]: unknown field 'colour' (name, settings)");
  EXPECT_EQ(refused("{").rfind("not JSON: ", 0), 0u) << refused("{");
  // Members of a set study, and what is not one.
  EXPECT_FALSE(study_member("cal", "study:cal:@e0.7:seed-1"));
  EXPECT_FALSE(study_member("cal", "study:cal:no-insert@:seed-1"));
  EXPECT_FALSE(study_member("cal", "study:cal:no-insert@a@b:seed-1"));
}

TEST(StudyProgress, TimeLeftFromRunningJobs) {
  auto running = [](double created, double wall, double eta, std::uint64_t grains) {
    v1::Job j = job(joined("study:s:k", std::to_string(static_cast<int>(created)), ":seed-1"),
                    v1::RUNNING, created, grains);
    j.mutable_progress()->set_wall_seconds(wall);
    j.mutable_progress()->set_eta_seconds(eta);
    j.mutable_progress()->set_end_time(600);
    return j;
  };
  // 300 s left of the running job, which takes 400 s for 1000 grains; a queued
  // one of 2000 grains: 800 s more.
  std::vector<StudyJob> jobs = study_jobs(
      "s", {running(1, 100, 300, 1000), job("study:s:q:seed-1", v1::QUEUED, 2, 2000),
            job("study:s:d:seed-1", v1::SUCCEEDED, 0)});
  ASSERT_EQ(jobs.size(), 3u);
  EXPECT_DOUBLE_EQ(*study_time_left(jobs), 1100.0);
  EXPECT_EQ(study_summary("s", jobs),
            "study s: 1 of 3 succeeded, 1 running, 1 queued; time left ~18m20s");
  EXPECT_FALSE(study_finished(jobs));

  // Two running at once: the work left is shared by two.
  jobs = study_jobs("s", {running(1, 100, 300, 1000), running(2, 200, 100, 1000),
                          job("study:s:q:seed-1", v1::QUEUED, 3, 1000)});
  EXPECT_DOUBLE_EQ(*study_time_left(jobs), (300.0 + 100.0 + 1000.0 * 700.0 / 2000.0) / 2.0);

  // Nothing running yet (or only settling, eta unknown): no estimate.
  jobs = study_jobs("s", {job("study:s:q:seed-1", v1::QUEUED, 3)});
  EXPECT_FALSE(study_time_left(jobs));
  v1::Job settling = running(1, 10, -1, 1000);
  settling.mutable_progress()->set_end_time(0);
  jobs = study_jobs("s", {settling});
  EXPECT_FALSE(study_time_left(jobs));
  EXPECT_EQ(study_summary("s", jobs), "study s: 0 of 1 succeeded, 1 running; time left unknown");

  jobs = study_jobs("s", {job("study:s:a:seed-1", v1::SUCCEEDED, 1),
                          job("study:s:b:seed-1", v1::FAILED, 2)});
  EXPECT_TRUE(study_finished(jobs));
  EXPECT_EQ(*study_time_left(jobs), 0.0);
  EXPECT_EQ(study_summary("s", jobs), "study s: 1 of 2 succeeded, 1 failed");
}

TEST(StudyManifest, RecordsTheFilesFetched) {
  const std::vector<StudyJob> jobs =
      study_jobs("s", {job("study:s:a:seed-1", v1::SUCCEEDED, 1),
                       job("study:s:b:seed-2", v1::RUNNING, 2)});
  std::vector<FetchedJob> fetched = {{jobs[0],
                                      FetchedFile{"a-seed-1.summary.h5", 1234, "ab12",
                                                  {"count_large", "count_small"}},
                                      std::nullopt},
                                     {jobs[1], std::nullopt, std::nullopt}};
  std::string json = study_manifest_json("s", "127.0.0.1:1", 1.5e9, fetched);
  EXPECT_EQ(json.find("\"partial\""), std::string::npos) << "only a partial summary says so";
  EXPECT_NE(json.find("\"key\": \"a\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"state\": \"RUNNING\""), std::string::npos) << json;
  const std::vector<RecordedFiles> back = study_manifest_files(json);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].job_id, jobs[0].job.id());
  ASSERT_TRUE(back[0].summary);
  EXPECT_EQ(back[0].summary->name, "a-seed-1.summary.h5");
  EXPECT_EQ(back[0].summary->bytes, 1234u);
  EXPECT_EQ(back[0].summary->sha256, "ab12");
  EXPECT_EQ(back[0].summary->frame_fields,
            (std::vector<std::string>{"count_large", "count_small"}));
  EXPECT_FALSE(back[0].result);
  EXPECT_FALSE(back[0].summary->partial);
  EXPECT_FALSE(back[1].summary);
  EXPECT_TRUE(study_manifest_files("not json").empty());
  // The running job's summary as far as it got (study fetch --partial).
  fetched[1].summary = FetchedFile{"b-seed-2.summary.h5", 99, "cd34", {"count_large"}, true};
  json = study_manifest_json("s", "127.0.0.1:1", 1.5e9, fetched);
  EXPECT_NE(json.find("\"partial\": true"), std::string::npos) << json;
  const std::vector<RecordedFiles> again = study_manifest_files(json);
  ASSERT_TRUE(again[1].summary);
  EXPECT_TRUE(again[1].summary->partial);
  EXPECT_FALSE(again[0].summary->partial);
}

// A study fetched from a new server (the old one's journal gone with its
// machine) keeps the earlier server's members whose files are still in place;
// a member both have is the new server's; one whose file is gone is dropped.
TEST(StudyManifest, KeepsAnEarlierServersJobsWhoseFilesAreThere) {
  const std::vector<StudyJob> old_jobs =
      study_jobs("s", {job("study:s:a:seed-1", v1::SUCCEEDED, 1),
                       job("study:s:b:seed-1", v1::SUCCEEDED, 2),
                       job("study:s:c:seed-1", v1::SUCCEEDED, 3)});
  const std::string earlier = study_manifest_json(
      "s", "old:1", 1e9,
      {{old_jobs[0], FetchedFile{"a-seed-1.summary.h5", 1, "aa", {}}, std::nullopt},
       {old_jobs[1], FetchedFile{"b-seed-1.summary.h5", 2, "bb", {}}, std::nullopt},
       {old_jobs[2], FetchedFile{"c-seed-1.summary.h5", 3, "cc", {}}, std::nullopt}});
  const std::vector<StudyJob> new_jobs =
      study_jobs("s", {job("study:s:b:seed-1", v1::SUCCEEDED, 4),
                       job("study:s:d:seed-1", v1::SUCCEEDED, 5)});
  std::vector<FetchedJob> fetched = {
      {new_jobs[0], FetchedFile{"b-seed-1.summary.h5", 20, "b2", {}}, std::nullopt},
      {new_jobs[1], FetchedFile{"d-seed-1.summary.h5", 5, "dd", {}}, std::nullopt}};
  auto there = [](const FetchedFile& f) { return f.sha256 != "cc"; };  // c's file is gone
  const std::string json = study_manifest_json("s", "new:2", 2e9, fetched, earlier, there);
  const std::vector<RecordedFiles> back = study_manifest_files(json);
  std::vector<std::string> ids;
  for (const RecordedFiles& r : back) ids.push_back(r.job_id);
  EXPECT_EQ(ids, (std::vector<std::string>{new_jobs[0].job.id(), new_jobs[1].job.id(),
                                           old_jobs[0].job.id()}));
  EXPECT_EQ(back[0].summary->sha256, "b2");  // the new server's b, not the old one's
  EXPECT_NE(json.find("\"from_server\": \"old:1\""), std::string::npos) << json;
  // Without an earlier manifest, only this fetch's jobs.
  EXPECT_EQ(study_manifest_files(study_manifest_json("s", "new:2", 2e9, fetched)).size(), 2u);
}

}  // namespace
}  // namespace granflow::client
