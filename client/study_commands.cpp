// granflow study: submit, watch, status and fetch a study's jobs (study.hpp).
#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "args.hpp"
#include "commands.hpp"
#include "connection.hpp"
#include "fetch.hpp"
#include "granflow/v1/service.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "status.hpp"
#include "study.hpp"
#include "watch.hpp"

namespace granflow::client {
namespace {

// Every job whose request id has the study's prefix, all pages.
std::vector<StudyJob> find_study(Connection& connection, const std::string& name) {
  v1::ListJobsRequest request;
  request.set_request_id_prefix(study_prefix(name));
  request.set_page_size(1000);
  std::vector<v1::Job> jobs;
  std::set<std::string> tokens_seen;
  for (;;) {
    const v1::ListJobsResponse page = connection.call(&v1::Granflow::Stub::ListJobs, request);
    jobs.insert(jobs.end(), page.jobs().begin(), page.jobs().end());
    if (page.next_page_token().empty()) break;
    if (!tokens_seen.insert(page.next_page_token()).second)
      throw Failure(kExitOther,
                    "the server sent the page token '" + page.next_page_token() + "' twice");
    request.set_page_token(page.next_page_token());
  }
  // A server without request_id_prefix sends every job: study_jobs keeps the study's.
  return study_jobs(name, jobs);
}

std::vector<StudyJob> find_study_or_fail(Connection& connection, const std::string& name) {
  std::vector<StudyJob> jobs = find_study(connection, name);
  if (jobs.empty())
    throw Failure(
        kExitNotFound,
        "study '" + name + "': no jobs on this server (granflow study submit " + name + " ...)");
  return jobs;
}

int study_submit(Invocation& inv) {
  StudyPlan plan;
  plan.name = inv.study_name;
  plan.presets = inv.study_presets;
  plan.seeds = inv.study_seeds;
  plan.common = inv.submit;
  try {
    std::vector<VaryList> lists;
    for (const Invocation::Vary& v : inv.study_vary) lists.emplace_back(v.path, v.values);
    std::vector<ParameterSet> from_file;
    if (!inv.study_sets_path.empty()) {
      try {
        from_file = parameter_sets_from_json(read_file(inv.study_sets_path));
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(inv.study_sets_path + ": " + e.what());
      }
    }
    plan.sets = combine_sets(from_file, vary_sets(lists));
  } catch (const std::invalid_argument& e) {
    throw Failure(kExitUsage, "study submit: " + std::string(e.what()));
  }
  for (const std::string& path : inv.study_scene_paths) {
    try {
      plan.scenes.push_back(scene_from_json(read_file(path)));
    } catch (const SceneJsonError& e) {
      throw Failure(kExitInvalidArgument, path + ": " + e.what());
    }
  }
  std::vector<v1::SubmitJobRequest> requests;
  try {
    requests = study_requests(plan);
  } catch (const std::invalid_argument& e) {
    throw Failure(kExitUsage, "study submit: " + std::string(e.what()));
  }
  Connection connection(inv.global);
  std::set<std::string> there;
  for (const StudyJob& j : find_study(connection, plan.name)) there.insert(j.job.request_id());
  // A member's refusal names the member: which preset, set and seed.
  auto send = [&](v1::SubmitJobRequest r, bool validate_only) {
    r.set_validate_only(validate_only);
    const std::optional<StudyMember> m = study_member(plan.name, r.request_id());
    const std::string who = m->case_name() + " seed " + std::to_string(m->seed);
    try {
      return connection.call(&v1::Granflow::Stub::SubmitJob, r);
    } catch (const RpcFailure& e) {
      std::string message = who + ": " + e.what();
      if (e.status().error_code() == grpc::StatusCode::INVALID_ARGUMENT &&
          std::string_view(e.what()).starts_with("request_id:"))
        message += " (study '" + plan.name +
                   "' was submitted before with other settings; keep them, or name another study)";
      throw RpcFailure(grpc::Status(e.status().error_code(), message));
    }
  };
  // Every member checked first (validate_only), so that a study with one bad
  // member (a set the guard refuses, a path that names no field) submits none.
  for (const v1::SubmitJobRequest& r : requests) send(r, true);
  for (const v1::SubmitJobRequest& r : requests) {
    const v1::Job job = send(r, false);
    const std::optional<StudyMember> m = study_member(plan.name, r.request_id());
    std::printf("%s seed %llu: %s %s (%s)\n", m->case_name().c_str(),
                static_cast<unsigned long long>(m->seed), job.id().c_str(),
                v1::JobState_Name(job.state()).c_str(),
                there.count(r.request_id()) ? "already submitted" : "submitted");
  }
  // The whole study, not only this submit's jobs (a study can grow by seeds).
  std::printf("%s\n", study_summary(plan.name, find_study(connection, plan.name)).c_str());
  return kExitOk;
}

void print_study(const std::string& name, const std::vector<StudyJob>& jobs) {
  for (const std::string& line : study_lines(jobs)) std::printf("%s\n", line.c_str());
  std::printf("%s\n", study_summary(name, jobs).c_str());
}

int study_exit(const std::vector<StudyJob>& jobs) {
  for (const StudyJob& j : jobs)
    if (j.job.state() != v1::SUCCEEDED) return kExitJobFailed;
  return kExitOk;
}

// Polls the study's jobs until every one has ended. On a terminal the lines
// are redrawn in place every 2 s; otherwise they are printed when a job's
// state changes and at least every minute. A server that goes away (a
// restart) is waited for, up to 10 minutes.
int study_watch(const Invocation& inv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  const bool tty = ::isatty(STDOUT_FILENO) != 0;
  const auto poll = std::chrono::seconds(tty ? 2 : 5);
  const auto every = std::chrono::seconds(60);
  std::optional<Connection> connection;
  std::size_t drawn = 0;  // lines on screen to redraw (terminal)
  std::string last_states;
  auto last_print = std::chrono::steady_clock::now() - every;
  auto unreachable_since = std::optional<std::chrono::steady_clock::time_point>();
  for (;;) {
    std::vector<StudyJob> jobs;
    try {
      if (!connection) connection.emplace(inv.global);
      jobs = find_study_or_fail(*connection, inv.study_name);
      unreachable_since.reset();
    } catch (const RpcFailure& e) {
      if (e.status().error_code() != grpc::StatusCode::UNAVAILABLE) throw;
      const auto now = std::chrono::steady_clock::now();
      if (!unreachable_since) {
        unreachable_since = now;
        std::fprintf(stderr, "granflow: warning: %s; retrying for up to 10 minutes\n", e.what());
      }
      if (now - *unreachable_since > std::chrono::minutes(10)) throw;
      connection.reset();
      std::this_thread::sleep_for(poll);
      continue;
    }
    std::string states;
    for (const StudyJob& j : jobs) states += v1::JobState_Name(j.job.state()) + ",";
    const auto now = std::chrono::steady_clock::now();
    const bool done = study_finished(jobs);
    if (tty) {
      if (drawn > 0) std::printf("\033[%zuF\033[J", drawn);
      print_study(inv.study_name, jobs);
      drawn = jobs.size() + 1;
    } else if (done || states != last_states || now - last_print >= every) {
      print_study(inv.study_name, jobs);
      std::printf("\n");
      last_print = now;
    }
    std::fflush(stdout);
    last_states = states;
    if (done) return study_exit(jobs);
    std::this_thread::sleep_for(poll);
  }
}

int study_status(const Invocation& inv) {
  Connection connection(inv.global);
  print_study(inv.study_name, find_study_or_fail(connection, inv.study_name));
  return kExitOk;
}

// "" when the file cannot be read (it is then fetched again).
std::string file_sha256(const std::filesystem::path& path) {
  try {
    return granflow::sha256_file(path);
  } catch (const std::runtime_error&) {
    return {};
  }
}

// study.json, through a temporary file and a rename.
void write_manifest(const std::filesystem::path& dir, const std::string& text) {
  const std::filesystem::path tmp = dir / "study.json.tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << text;
    if (!out.flush()) throw Failure(kExitOther, "cannot write " + tmp.string());
  }
  std::error_code ec;
  std::filesystem::rename(tmp, dir / "study.json", ec);
  if (ec) throw Failure(kExitOther, "cannot rename " + tmp.string() + ": " + ec.message());
}

int study_fetch(const Invocation& inv) {
  Connection connection(inv.global);
  const std::vector<StudyJob> jobs = find_study_or_fail(connection, inv.study_name);
  const std::filesystem::path dir = inv.output_path;
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw Failure(kExitOther, "cannot create " + dir.string() + ": " + ec.message());
  std::vector<RecordedFiles> recorded;
  std::string earlier;  // the manifest a previous fetch left here
  if (std::ifstream in(dir / "study.json"); in) {
    std::ostringstream text;
    text << in.rdbuf();
    earlier = text.str();
    recorded = study_manifest_files(earlier);
  }
  // A job of an earlier server that this one does not have stays in the
  // manifest while its files are here with their SHA-256.
  auto still_there = [&](const FetchedFile& f) {
    return f.name.find('/') == std::string::npos && file_sha256(dir / f.name) == f.sha256;
  };
  // The summaries' per-frame fields: what the report reads, unless asked.
  const std::vector<std::string> frame_fields = inv.frame_fields.value_or(kStudyFrameFields);
  // A file fetched before for this job, still there with its SHA-256 (and a
  // summary with the same per-frame fields, and whole), is kept. A partial
  // summary is fetched again: the job has gone on since, or ended.
  auto kept = [&](const std::string& id, bool summary,
                  const std::string& name) -> std::optional<FetchedFile> {
    for (const RecordedFiles& r : recorded) {
      const std::optional<FetchedFile>& f = summary ? r.summary : r.result;
      if (r.job_id == id && f && f->name == name && file_sha256(dir / name) == f->sha256 &&
          !f->partial && (!summary || f->frame_fields == frame_fields))
        return f;
    }
    return std::nullopt;
  };
  auto get = [&](const StudyJob& j, bool summary) {
    const std::string name = j.member.file_stem() + (summary ? ".summary.h5" : ".h5");
    if (std::optional<FetchedFile> f = kept(j.job.id(), summary, name)) {
      std::printf("%s: kept (%llu bytes, sha256 %s)\n", name.c_str(),
                  static_cast<unsigned long long>(f->bytes), f->sha256.c_str());
      return *f;
    }
    const FetchedFile f =
        summary ? download(connection, j.job.id(), "summary", dir / name, frame_fields)
                : download(connection, j.job.id(), "", dir / name);
    std::printf("%s: %llu bytes, sha256 %s\n", name.c_str(),
                static_cast<unsigned long long>(f.bytes), f.sha256.c_str());
    return f;
  };
  // --partial: a job not succeeded gives its summary as far as it got, or
  // nothing yet (FAILED_PRECONDITION: queued, settling, no checkpoint yet).
  auto so_far = [&](const StudyJob& j) -> std::optional<FetchedFile> {
    const std::string name = j.member.file_stem() + ".summary.h5";
    try {
      FetchedFile f = download(connection, j.job.id(), "summary", dir / name, frame_fields, true);
      std::printf("%s: %s, so far: %llu bytes, sha256 %s\n", name.c_str(),
                  v1::JobState_Name(j.job.state()).c_str(),
                  static_cast<unsigned long long>(f.bytes), f.sha256.c_str());
      return f;
    } catch (const RpcFailure& e) {
      if (e.status().error_code() != grpc::StatusCode::FAILED_PRECONDITION) throw;
      std::printf("%s: %s, nothing so far (%s)\n", j.member.file_stem().c_str(),
                  v1::JobState_Name(j.job.state()).c_str(), e.status().error_message().c_str());
      return std::nullopt;
    }
  };
  std::vector<FetchedJob> fetched;
  for (const StudyJob& j : jobs) fetched.push_back({j, std::nullopt, std::nullopt});
  const double now = static_cast<double>(std::time(nullptr));
  int missing = 0, partial = 0;
  for (FetchedJob& f : fetched) {
    if (f.job.job.state() != v1::SUCCEEDED) {
      ++missing;
      if (inv.partial && (f.summary = so_far(f.job))) {
        ++partial;
        write_manifest(dir, study_manifest_json(inv.study_name, inv.global.server, now, fetched,
                                                earlier, still_there));
      } else if (!inv.partial) {
        std::printf("%s: %s, nothing to fetch\n", f.job.member.file_stem().c_str(),
                    v1::JobState_Name(f.job.job.state()).c_str());
      }
      continue;
    }
    f.summary = get(f.job, true);
    if (inv.study_full) f.result = get(f.job, false);
    // After each job, so that an interrupted fetch keeps what it has.
    write_manifest(dir, study_manifest_json(inv.study_name, inv.global.server, now, fetched,
                                            earlier, still_there));
  }
  write_manifest(dir, study_manifest_json(inv.study_name, inv.global.server, now, fetched, earlier,
                                          still_there));
  std::printf("%s: %zu of %zu jobs fetched", (dir / "study.json").string().c_str(),
              fetched.size() - static_cast<std::size_t>(missing), fetched.size());
  if (inv.partial) std::printf(", %d as far as they got", partial);
  std::printf("\n");
  if (missing > 0) {
    std::fprintf(stderr, "granflow: study %s: %d of %zu jobs have not succeeded (yet)\n",
                 inv.study_name.c_str(), missing, fetched.size());
    return kExitJobFailed;
  }
  return kExitOk;
}

}  // namespace

int study(Invocation& inv) {
  switch (inv.study_action) {
    case StudyAction::kSubmit:
      return study_submit(inv);
    case StudyAction::kWatch:
      return study_watch(inv);
    case StudyAction::kStatus:
      return study_status(inv);
    case StudyAction::kFetch:
      return study_fetch(inv);
  }
  return kExitOther;
}

}  // namespace granflow::client
