// A study: a named set of jobs run and reported together (docs/study.md), e.g.
// the paper's seven presets at one depth and duration, times some fill seeds.
//
// A study lives in the client, not in the server: its jobs are ordinary jobs
// whose request ids say which study, scene and seed they are,
//
//   request_id  study:<NAME>:<KEY>:seed-<S>     label  study <NAME>: <KEY>, seed <S>
//   request_id  study:<NAME>:<KEY>@<SET>:seed-<S>
//                                label  study <NAME>: <KEY>, set <SET>, seed <S>
//
// with KEY the preset's name (or a scene file's scene name) and SET the name
// of a parameter set (a parameter study: --vary, --sets), whose scene
// settings the job's request carries, so that a set submitted again with
// other values is refused like any other change. Submitting a
// study submits each job with its request id, so submitting it again (after
// an interruption, a lost reply, a server restart) submits only what the
// server does not have and never a duplicate; a study submitted again with
// other settings is refused by the server (the same request id with another
// request) before anything runs. Watching, fetching and reporting find the
// study's jobs by the request-id prefix "study:<NAME>:" (ListJobs'
// request_id_prefix).
//
// Nothing here talks to the server: main.cpp makes the calls.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "granflow/v1/scene.pb.h"
#include "granflow/v1/service.pb.h"

namespace granflow::client {

// The seven presets of the paper, in the order a study runs them: first the
// three of the paper's central claim, then the others.
const std::vector<std::string>& paper_study_presets();

// A parameter set of a parameter study: its name (a study word) and the scene
// settings (SceneSetting: a field path and its value) that make it.
struct ParameterSet {
  std::string name;
  std::vector<v1::SceneSetting> settings;
};

// The sets of --vary PATH=V1,V2,... lists: their product, the last list
// varying fastest, each named by its values, "<field>-<value>" joined by
// '_' (field: the path's last name, or the whole path where two lists end
// in the same name), e.g. "restitution-0.7_mu-0.3". Throws
// std::invalid_argument for an empty list, a name that is not a study word,
// two sets of one name, or more than kMaxStudySets sets.
using VaryList = std::pair<std::string, std::vector<std::string>>;
std::vector<ParameterSet> vary_sets(const std::vector<VaryList>& lists);

// The sets of a parameter set file (docs/study.md):
//   {"sets": [{"name": "silbert"},
//             {"name": "e0.7", "settings": {"contacts.default_law.linear.restitution": 0.7,
//                                            "contacts.default_law.linear.contact_time": 3.6e-3}}]}
// a value a number (written back in its shortest exact form), true/false or
// a string; settings in the order of their paths. Throws std::invalid_argument
// naming the entry for anything else.
std::vector<ParameterSet> parameter_sets_from_json(const std::string& json);

// The product of two lists of sets, names joined by '_' and settings
// appended; an empty list is the identity.
std::vector<ParameterSet> combine_sets(const std::vector<ParameterSet>& a,
                                       const std::vector<ParameterSet>& b);

inline constexpr std::size_t kMaxStudySets = 256;

// What `granflow study submit` was told. Either presets (with the overrides
// in `preset`, whose name and seed are set per job) or scene files (already
// parsed, in `scenes`; their channel seed is set per job).
struct StudyPlan {
  std::string name;
  std::vector<std::string> presets;  // empty with scenes: the paper's seven
  std::vector<v1::Scene> scenes;
  std::vector<std::uint64_t> seeds;  // empty: 1 (presets), the file's seed (scenes)
  std::vector<ParameterSet> sets;    // empty: none (every job as `common` says)
  // The request every job starts from: snapshot_fields, measure, threads,
  // and for presets the overrides in its preset (depth, duration,
  // output_interval).
  v1::SubmitJobRequest common;
};

// A study name or key: 1-64 characters of [A-Za-z0-9._-]. Throws
// std::invalid_argument saying what is wrong with `what` (e.g. "study name").
void check_study_word(std::string_view what, std::string_view word);

// "study:<name>:"
std::string study_prefix(std::string_view name);

// The jobs' requests, in submission order (per key, per set, its seeds in
// order); a set's settings follow the common ones (common.settings).
// Throws std::invalid_argument for a bad name, key or seed list.
std::vector<v1::SubmitJobRequest> study_requests(const StudyPlan& plan);

// Which job of the study a request id is: KEY, SET and seed; nullopt when it
// is not "study:<name>:<KEY>[@<SET>]:seed-<S>".
struct StudyMember {
  std::string key;
  std::string set;  // empty: the study has no parameter sets
  std::uint64_t seed = 0;
  std::string case_name() const;  // "<KEY>" or "<KEY>@<SET>"
  std::string file_stem() const;  // "<KEY>[@<SET>]-seed-<S>", the fetched files' names
};
std::optional<StudyMember> study_member(std::string_view name, std::string_view request_id);

// The study's jobs found on the server, each with its place in the study;
// jobs that are not members (a request id with the prefix but another shape)
// are left out.
struct StudyJob {
  StudyMember member;
  v1::Job job;
};
std::vector<StudyJob> study_jobs(std::string_view name, const std::vector<v1::Job>& jobs);

// One line of `study watch` / `study status` per job, aligned:
//   "no-insert        seed 1  RUNNING    flow  42.0%  t 252/600  eta 1h02m  2.1e+07 p-s/s"
std::vector<std::string> study_lines(const std::vector<StudyJob>& jobs);

// The study's time left [s], from its unfinished jobs: a running job's own
// estimate (the server's eta), a queued job's from the wall time per grain of
// the study's running jobs (elapsed + eta, over grains) times its grains; the
// sum over jobs divided by the number running (the server's concurrency as
// seen). nullopt while no job gives an estimate (none running yet), 0 when
// every job has ended.
std::optional<double> study_time_left(const std::vector<StudyJob>& jobs);

// The summary line: "study paper: 3 of 7 succeeded, 1 running, 3 queued; time left ~9h12m".
std::string study_summary(std::string_view name, const std::vector<StudyJob>& jobs);

// Every job has ended (SUCCEEDED, FAILED or CANCELLED).
bool study_finished(const std::vector<StudyJob>& jobs);

// study.json, written by `study fetch` beside the files it fetched: the study,
// the server, when, and per job its key, seed, ids, state, times, error and
// the files fetched (name, bytes, SHA-256, and for a summary the per-frame
// fields it keeps, when not all; absent until fetched). scripts/study.py reads
// it to know which file is which case.
struct FetchedFile {
  std::string name;  // in the study's directory
  std::uint64_t bytes = 0;
  std::string sha256;
  std::vector<std::string> frame_fields;  // a summary's, as asked for; empty: every one
  // A summary as far as a job not succeeded got (study fetch --partial):
  // "partial": true in study.json, and never kept by a later fetch.
  bool partial = false;
};
struct FetchedJob {
  StudyJob job;
  std::optional<FetchedFile> summary, result;
};
// `earlier`: the study.json a previous fetch left in the directory (its text;
// empty: none). Its entries for members this fetch has no job for (the study
// moved to another server, whose journal lacks the jobs that ran before) stay
// in the manifest, marked with the server they came from, as long as
// `still_there` finds their files in place (name and SHA-256).
std::string study_manifest_json(
    std::string_view name, std::string_view server, double fetched_at,
    const std::vector<FetchedJob>& jobs, const std::string& earlier = {},
    const std::function<bool(const FetchedFile&)>& still_there = {});

// The files a previous fetch recorded in study.json, by job id (to skip what
// is already here). Unreadable or malformed text gives an empty list.
struct RecordedFiles {
  std::string job_id;
  std::optional<FetchedFile> summary, result;
};
std::vector<RecordedFiles> study_manifest_files(const std::string& json);

}  // namespace granflow::client
