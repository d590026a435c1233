// granflow: the thin client of the granflow job server
// (proto/granflow/v1/service.proto; usage in docs/client.md and `granflow --help`).
//
//   granflow [--server HOST:PORT] [--timeout SECONDS] COMMAND ...
//   granflow submit SCENE.json | --preset NAME [overrides] [--watch ...]
//   granflow watch ID [--events] [--snapshot-dir DIR]
//   granflow get ID [--json]
//   granflow list [--state S,...] [--page-size N] [--page-token T] [--all]
//   granflow cancel ID
//   granflow fetch ID -o FILE [--file h5|xdmf|average.xdmf]
//   granflow suggest-dt SCENE.json | --preset NAME [overrides] --quantity Q --accuracy E
//   granflow study submit|watch|status|fetch NAME ...   (client/study.hpp)
//
// The server comes from --server, else $GRANFLOW_SERVER, else 127.0.0.1:50051.
// Every call has a deadline: --timeout (default 10 s) for connecting and for
// each unary call; the watch and fetch streams run as long as they need, with
// HTTP/2 keepalive pings to notice a server that went away.
//
// Exit codes (client/status.hpp):
//   0 success (watch: the job SUCCEEDED)      5 INVALID_ARGUMENT
//   1 the watched job FAILED or was CANCELLED 6 RESOURCE_EXHAUSTED
//   2 usage error                             7 FAILED_PRECONDITION
//   3 UNAVAILABLE or DEADLINE_EXCEEDED        8 any other error
//   4 NOT_FOUND                               9 UNAUTHENTICATED or PERMISSION_DENIED
// Every gRPC error prints "granflow: <STATUS_CODE>: <message>" on stderr.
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

namespace {

using namespace granflow::client;
namespace v1 = granflow::v1;

std::string local_time(double unix_seconds, const char* format) {
  if (!(unix_seconds > 0.0)) return "-";
  const auto t = static_cast<std::time_t>(unix_seconds);
  std::tm tm{};
  localtime_r(&t, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, format, &tm);
  return buf;
}

// ---- the other commands ----
// Reads the scene file of submit and suggest-dt into inv.submit.scene.
void read_scene(Invocation& inv) {
  if (inv.scene_path.empty()) return;
  try {
    *inv.submit.mutable_scene() = scene_from_json(read_file(inv.scene_path));
  } catch (const SceneJsonError& e) {
    throw Failure(kExitInvalidArgument, inv.scene_path + ": " + e.what());
  }
}

int submit(Invocation& inv) {
  read_scene(inv);
  Connection connection(inv.global);
  const v1::Job job = connection.call(&v1::Granflow::Stub::SubmitJob, inv.submit);
  std::printf("%s\n", job.id().c_str());
  std::fflush(stdout);
  if (!inv.watch_after_submit) return kExitOk;
  return watch(connection, job.id(), inv.watch);
}

v1::Job get_job(Connection& connection, const std::string& id) {
  v1::GetJobRequest request;
  request.set_id(id);
  return connection.call(&v1::Granflow::Stub::GetJob, request);
}

int get(const Invocation& inv) {
  Connection connection(inv.global);
  const v1::Job job = get_job(connection, inv.job_id);
  if (inv.json) {
    google::protobuf::util::JsonPrintOptions options;
    options.add_whitespace = true;
    options.preserve_proto_field_names = true;
    options.always_print_primitive_fields = true;
    std::string out;
    const auto status = google::protobuf::util::MessageToJsonString(job, &out, options);
    if (!status.ok()) throw Failure(kExitOther, std::string(status.message()));
    std::printf("%s", out.c_str());
    return kExitOk;
  }
  auto row = [](const char* key, const std::string& value) {
    std::printf("%-10s %s\n", key, value.c_str());
  };
  constexpr const char* kTime = "%Y-%m-%d %H:%M:%S";
  row("id", job.id());
  row("state", v1::JobState_Name(job.state()));
  if (!job.label().empty()) row("label", job.label());
  row("scene", job.scene_name().empty() ? "-" : job.scene_name());
  if (!job.request_id().empty()) row("request", job.request_id());
  row("created", local_time(job.created(), kTime));
  row("started", local_time(job.started(), kTime));
  row("finished", local_time(job.finished(), kTime));
  row("attempts", std::to_string(job.attempts()));
  row("grains", std::to_string(job.grains()));
  row("threads", std::to_string(job.threads()));
  if (job.ranks() > 1) row("ranks", std::to_string(job.ranks()));
  if (!job.slurm_job_id().empty()) row("slurm job", job.slurm_job_id());
  if (!job.bed().empty()) row("bed", job.bed());
  if (job.has_progress()) row("progress", progress_line(job.progress()));
  if (job.result_bytes() > 0 || !job.result_sha256().empty()) {
    row("result", std::to_string(job.result_bytes()) + " bytes, sha256 " + job.result_sha256());
  }
  if (!job.error().empty()) row("error", job.error());
  if (!job.owner().empty()) row("owner", job.owner());
  if (job.files_removed() > 0) row("removed", local_time(job.files_removed(), kTime));
  return kExitOk;
}

std::string progress_cell(const v1::Job& job) {
  if (job.files_removed() > 0) return "removed";
  if (job.state() == v1::SUCCEEDED) return "done";
  if (!job.has_progress()) return "-";
  const v1::Progress& p = job.progress();
  char buf[64];
  if (const auto f = flow_fraction(p)) {
    std::snprintf(buf, sizeof buf, "%.1f%%", 100.0 * *f);
  } else {
    std::snprintf(buf, sizeof buf, "%s t=%.1f", p.phase().empty() ? "?" : p.phase().c_str(),
                  p.time());
  }
  return buf;
}

int list(Invocation& inv) {
  Connection connection(inv.global);
  std::vector<std::array<std::string, 5>> rows = {
      {"ID", "STATE", "LABEL/SCENE", "CREATED", "PROGRESS"}};
  std::set<std::string> tokens_seen;
  for (;;) {
    const v1::ListJobsResponse page = connection.call(&v1::Granflow::Stub::ListJobs, inv.list);
    for (const v1::Job& job : page.jobs()) {
      std::string name = job.label().empty() ? job.scene_name() : job.label();
      if (name.size() > 40) name = name.substr(0, 37) + "...";
      rows.push_back({job.id(), v1::JobState_Name(job.state()), name.empty() ? "-" : name,
                      local_time(job.created(), "%Y-%m-%d %H:%M"), progress_cell(job)});
    }
    const std::string& next = page.next_page_token();
    if (next.empty()) break;
    if (!inv.all_pages) {
      std::fprintf(stderr, "granflow: more jobs: --all, or --page-token %s\n", next.c_str());
      break;
    }
    if (!tokens_seen.insert(next).second) {
      throw Failure(kExitOther, "the server sent the page token '" + next + "' twice");
    }
    inv.list.set_page_token(next);
  }
  std::array<std::size_t, 5> width{};
  for (const auto& r : rows)
    for (std::size_t c = 0; c < r.size(); ++c) width[c] = std::max(width[c], r[c].size());
  for (const auto& r : rows) {
    std::string line;
    for (std::size_t c = 0; c < r.size(); ++c) {
      line += r[c];
      if (c + 1 < r.size()) line += std::string(width[c] - r[c].size() + 2, ' ');
    }
    std::printf("%s\n", line.c_str());
  }
  return kExitOk;
}

int delete_job(const Invocation& inv) {
  Connection connection(inv.global);
  v1::DeleteJobRequest request;
  request.set_id(inv.job_id);
  const v1::Job job = connection.call(&v1::Granflow::Stub::DeleteJob, request);
  std::printf("%s files removed\n", job.id().c_str());
  return kExitOk;
}

int cancel(const Invocation& inv) {
  Connection connection(inv.global);
  v1::CancelJobRequest request;
  request.set_id(inv.job_id);
  const v1::Job job = connection.call(&v1::Granflow::Stub::CancelJob, request);
  std::printf("%s %s\n", job.id().c_str(), v1::JobState_Name(job.state()).c_str());
  return kExitOk;
}

// grpc.health.v1.Health/Check: exit 0 when SERVING, 1 otherwise.
int health(const Invocation& inv) {
  Connection connection(inv.global);
  auto stub = grpc::health::v1::Health::NewStub(connection.channel());
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + connection.timeout());
  connection.prepare(context);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(inv.health_service);
  grpc::health::v1::HealthCheckResponse response;
  grpc::Status status = stub->Check(&context, request, &response);
  if (!status.ok()) throw RpcFailure(std::move(status));
  const std::string name =
      grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
  std::printf("%s\n", name.c_str());
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING ? kExitOk
                                                                             : kExitJobFailed;
}

int fetch(const Invocation& inv) {
  Connection connection(inv.global);
  const FetchedFile f =
      download(connection, inv.job_id, inv.file, inv.output_path,
               inv.frame_fields.value_or(std::vector<std::string>{}), inv.partial);
  std::printf("%s: %llu bytes, sha256 %s\n", inv.output_path.c_str(),
              static_cast<unsigned long long>(f.bytes), f.sha256.c_str());
  return kExitOk;
}

// suggest-dt: 'key value' lines, numbers with full precision.
int suggest_dt(Invocation& inv) {
  read_scene(inv);
  v1::SuggestTimeStepRequest request = inv.suggest;
  if (inv.submit.has_scene())
    *request.mutable_scene() = inv.submit.scene();
  else
    *request.mutable_preset() = inv.submit.preset();
  *request.mutable_settings() = inv.submit.settings();
  Connection connection(inv.global);
  const v1::SuggestTimeStepResponse r =
      connection.call(&v1::Granflow::Stub::SuggestTimeStep, request);
  std::printf("time_step %.9g\n", r.time_step());
  std::printf("fraction %.9g\n", r.fraction());
  std::printf("predicted_error %.9g\n", r.predicted_error());
  std::printf("stability_time_scale %.9g\n", r.stability_time_scale());
  std::printf("stiffest_pair %s\n", r.stiffest_pair().c_str());
  std::printf("guard_time_step_max %.9g\n", r.guard_time_step_max());
  std::printf("limited_by %s\n", r.limited_by_guard()   ? "guard"
                                 : r.limited_by_range() ? "range"
                                                        : "accuracy");
  std::printf("definition %s\n", r.definition().c_str());
  return kExitOk;
}

int run(Invocation& inv) {
  switch (inv.command) {
    case Command::kHelp:
      std::printf("%s", help_text(inv.help_topic).c_str());
      return kExitOk;
    case Command::kSubmit:
      return submit(inv);
    case Command::kWatch: {
      Connection connection(inv.global);
      return watch(connection, inv.job_id, inv.watch);
    }
    case Command::kGet:
      return get(inv);
    case Command::kList:
      return list(inv);
    case Command::kCancel:
      return cancel(inv);
    case Command::kFetch:
      return fetch(inv);
    case Command::kHealth:
      return health(inv);
    case Command::kSuggestDt:
      return suggest_dt(inv);
    case Command::kStudy:
      return study(inv);
    case Command::kDelete:
      return delete_job(inv);
  }
  return kExitOther;
}

}  // namespace

int main(int argc, char** argv) {
  Invocation inv;
  try {
    const char* env = std::getenv("GRANFLOW_SERVER");
    inv = parse_command_line(std::vector<std::string>(argv + 1, argv + argc),
                             env ? std::optional<std::string>(env) : std::nullopt);
    // TLS and identity from the environment, where no flag gave them. The
    // client's own names: a client run in the server's environment (the
    // image's health check) must not take the server's certificate, key and
    // accounts (GRANFLOW_TLS_CERT, GRANFLOW_TLS_KEY, GRANFLOW_TOKEN_FILE) for
    // its own.
    for (auto [value, name] : {std::pair{&inv.global.tls_ca, "GRANFLOW_TLS_CA"},
                               std::pair{&inv.global.tls_cert, "GRANFLOW_CLIENT_CERT"},
                               std::pair{&inv.global.tls_key, "GRANFLOW_CLIENT_KEY"},
                               std::pair{&inv.global.token_file, "GRANFLOW_CLIENT_TOKEN_FILE"},
                               std::pair{&inv.global.token, "GRANFLOW_TOKEN"}})
      if (const char* v = std::getenv(name); value->empty() && v != nullptr) *value = v;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "granflow: %s\n(granflow --help for usage)\n", e.what());
    return kExitUsage;
  }
  try {
    return run(inv);
  } catch (const RpcFailure& e) {
    std::fprintf(stderr, "granflow: %s: %s\n",
                 std::string(status_code_name(e.status().error_code())).c_str(), e.what());
    return exit_code_for(e.status().error_code());
  } catch (const Failure& e) {
    std::fprintf(stderr, "granflow: %s\n", e.what());
    return e.code();
  } catch (const FetchError& e) {
    std::fprintf(stderr, "granflow: fetch: %s; %s not written\n", e.what(),
                 inv.output_path.c_str());
    return kExitOther;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "granflow: %s\n", e.what());
    return kExitOther;
  }
}
