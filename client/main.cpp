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
#include <thread>
#include <fstream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "args.hpp"
#include "grpc/health/v1/health.grpc.pb.h"
#include "fetch.hpp"
#include "granflow/v1/service.grpc.pb.h"
#include "status.hpp"
#include "study.hpp"
#include "watch.hpp"

namespace {

using namespace granflow::client;
namespace v1 = granflow::v1;

// A failure that ends the program with `code` after printing its message.
class Failure : public std::runtime_error {
 public:
  Failure(int code, const std::string& message) : std::runtime_error(message), code_(code) {}
  int code() const { return code_; }

 private:
  int code_;
};

// A call that returned a status other than OK.
class RpcFailure : public std::runtime_error {
 public:
  explicit RpcFailure(grpc::Status status)
      : std::runtime_error(status.error_message()), status_(std::move(status)) {}
  const grpc::Status& status() const { return status_; }

 private:
  grpc::Status status_;
};

// Keepalive pings on an idle stream: a watch of a queued job can go minutes
// without an event. Servers refuse pings more often than every 5 minutes
// without data by default (GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS),
// so ping every 6.
constexpr int kKeepaliveTimeMs = 6 * 60 * 1000;
constexpr int kKeepaliveTimeoutMs = 20 * 1000;

std::string read_text_file(const std::string& flag, const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Failure(kExitUsage, flag + ": cannot read '" + path + "': " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// Whether a target reaches only this machine (a token may go there in plaintext).
bool loopback_target(std::string target) {
  if (target.starts_with("unix:")) return true;
  if (const auto scheme = target.find(":///"); scheme != std::string::npos) target = target.substr(scheme + 4);
  std::string host = target.substr(0, target.rfind(':'));
  if (host.starts_with("[") && host.ends_with("]")) host = host.substr(1, host.size() - 2);
  return host == "localhost" || host == "::1" || host.starts_with("127.");
}

// TLS (--tls-ca, a client certificate with --tls-cert/--tls-key) or plaintext.
std::shared_ptr<grpc::ChannelCredentials> channel_credentials(const GlobalOptions& o) {
  if (o.tls_cert.empty() != o.tls_key.empty())
    throw Failure(kExitUsage, "--tls-cert and --tls-key go together");
  if (o.tls_ca.empty() && o.tls_cert.empty()) return grpc::InsecureChannelCredentials();
  grpc::SslCredentialsOptions s;  // without --tls-ca: the system's roots
  if (!o.tls_ca.empty()) s.pem_root_certs = read_text_file("--tls-ca", o.tls_ca);
  if (!o.tls_cert.empty()) {
    s.pem_cert_chain = read_text_file("--tls-cert", o.tls_cert);
    s.pem_private_key = read_text_file("--tls-key", o.tls_key);
  }
  return grpc::SslCredentials(s);
}

// The token to send: --token-file's (its first line), else $GRANFLOW_TOKEN.
std::string call_token(const GlobalOptions& o) {
  std::string token = o.token;
  if (!o.token_file.empty()) {
    token = read_text_file("--token-file", o.token_file);
    token = token.substr(0, token.find_first_of("\r\n"));
  }
  while (!token.empty() && (token.back() == ' ' || token.back() == '\t')) token.pop_back();
  const bool tls = !o.tls_ca.empty() || !o.tls_cert.empty();
  if (!token.empty() && !tls && !loopback_target(o.server))
    throw Failure(kExitUsage, "refusing to send a token in plaintext to " + o.server +
                                  ": connect with TLS (--tls-ca or GRANFLOW_TLS_CA)");
  return token;
}

class Connection {
 public:
  explicit Connection(const GlobalOptions& options)
      : timeout_(std::chrono::duration_cast<std::chrono::milliseconds>(
            // at most a year: a longer one would overflow the clock
            std::chrono::duration<double>(std::min(options.timeout_seconds, 3.2e7)))),
        token_(call_token(options)) {
    char seconds[32];
    std::snprintf(seconds, sizeof seconds, "%g", options.timeout_seconds);
    seconds_ = seconds;
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, kKeepaliveTimeMs);
    args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, kKeepaliveTimeoutMs);
    channel_ = grpc::CreateCustomChannel(options.server, channel_credentials(options), args);
    // Waits through the channel's reconnect backoff, so a server that is
    // starting up is found if it listens within the timeout.
    if (!channel_->WaitForConnected(std::chrono::system_clock::now() + timeout_)) {
      throw RpcFailure(grpc::Status(grpc::StatusCode::UNAVAILABLE,
                                    "cannot reach the server at " + options.server + " within " +
                                        seconds_ + " s (--server, --timeout)"));
    }
    stub_ = v1::Granflow::NewStub(channel_);
  }

  v1::Granflow::Stub& stub() { return *stub_; }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  std::chrono::milliseconds timeout() const { return timeout_; }

  // Every call carries the token, when there is one.
  void prepare(grpc::ClientContext& context) const {
    if (!token_.empty()) context.AddMetadata("authorization", "Bearer " + token_);
  }

  // A unary call with the deadline --timeout; throws RpcFailure unless OK.
  template <typename Request, typename Response>
  Response call(grpc::Status (v1::Granflow::Stub::*method)(grpc::ClientContext*, const Request&,
                                                           Response*),
                const Request& request) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + timeout_);
    prepare(context);
    Response response;
    grpc::Status status = (stub_.get()->*method)(&context, request, &response);
    if (status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED) {
      status = grpc::Status(status.error_code(), status.error_message() + " (no answer within " +
                                                     seconds_ + " s; --timeout)");
    }
    if (!status.ok()) throw RpcFailure(std::move(status));
    return response;
  }

 private:
  std::string seconds_;  // --timeout as given, for messages
  std::chrono::milliseconds timeout_;
  std::string token_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Granflow::Stub> stub_;
};

std::string local_time(double unix_seconds, const char* format) {
  if (!(unix_seconds > 0.0)) return "-";
  const auto t = static_cast<std::time_t>(unix_seconds);
  std::tm tm{};
  localtime_r(&t, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, format, &tm);
  return buf;
}

// ---- watch ----

int terminal_columns() {
  winsize ws{};
  if (::ioctl(STDOUT_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 0) return ws.ws_col;
  if (const char* c = std::getenv("COLUMNS")) {
    const int n = std::atoi(c);
    if (n > 0) return n;
  }
  return 80;
}

// How watch prints: a bar redrawn in place (stdout a terminal), one line per
// progress event (stdout not a terminal), or one line per event (--events).
class WatchPrinter {
 public:
  enum class Mode { kBar, kLines, kEvents };

  WatchPrinter(std::string id, Mode mode) : id_(std::move(id)), mode_(mode) {}

  void event(const v1::JobEvent& e) {
    if (mode_ == Mode::kEvents) {
      std::printf("%s\n", event_line(e).c_str());
      return;
    }
    if (e.has_job()) {
      flush_pending();
      message("job " + id_ + ": " + v1::JobState_Name(e.job().state()));
    } else if (e.has_progress()) {
      if (mode_ == Mode::kLines) {
        // A log, not a screen: a line when the phase changes and otherwise
        // at most one per kLineSeconds; the last one held back is printed
        // before the next state change.
        const auto now = std::chrono::steady_clock::now();
        pending_ = progress_line(e.progress());
        if (e.progress().phase() != last_phase_ || now - last_line_ >= kLineSeconds) {
          last_phase_ = e.progress().phase();
          last_line_ = now;
          flush_pending();
        }
      } else {
        bar_ = progress_bar(e.progress(), terminal_columns());
        std::printf("\r\033[K%s", bar_.c_str());
        std::fflush(stdout);
      }
    }
  }

  // A line of its own; on a terminal above the bar, which is then redrawn.
  void message(const std::string& text) {
    if (mode_ == Mode::kEvents) return;
    if (mode_ == Mode::kBar && !bar_.empty()) {
      std::printf("\r\033[K%s\n%s", text.c_str(), bar_.c_str());
      std::fflush(stdout);
    } else {
      std::printf("%s\n", text.c_str());
    }
  }

  // "granflow: warning: ..." on stderr, off the bar's line.
  void warn(const std::string& text) {
    const bool redraw = mode_ == Mode::kBar && !bar_.empty();
    if (redraw) std::printf("\r\033[K");
    std::fflush(stdout);
    std::fprintf(stderr, "granflow: warning: %s\n", text.c_str());
    if (redraw) std::printf("%s", bar_.c_str());
    std::fflush(stdout);
  }

  // Leaves the last bar on screen and the cursor on a fresh line.
  void finish() {
    flush_pending();
    if (mode_ == Mode::kBar && !bar_.empty()) std::printf("\n");
    bar_.clear();
    std::fflush(stdout);
  }

 private:
  static constexpr std::chrono::seconds kLineSeconds{10};

  void flush_pending() {
    if (pending_.empty()) return;
    std::printf("%s\n", pending_.c_str());
    pending_.clear();
  }

  std::string id_;
  Mode mode_;
  std::string bar_;  // the bar on screen, empty if none
  // Lines mode: the progress line not yet printed, the last printed phase and time.
  std::string pending_;
  std::string last_phase_;
  std::chrono::steady_clock::time_point last_line_{};
};

int watch(Connection& connection, const std::string& id, const WatchOptions& options) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // a reader of a pipe sees each line as it comes
  const auto mode = options.events                 ? WatchPrinter::Mode::kEvents
                    : ::isatty(STDOUT_FILENO) != 0 ? WatchPrinter::Mode::kBar
                                                   : WatchPrinter::Mode::kLines;
  WatchPrinter printer(id, mode);
  SnapshotAssembler assembler;

  std::optional<v1::Job> job;
  std::uint64_t last = 0;  // the number of the last event handled
  bool down = false;  // the server is away; since when
  std::chrono::steady_clock::time_point down_since{};
  for (;;) {
    grpc::ClientContext context;  // no deadline: a job runs as long as it runs
    connection.prepare(context);
    v1::WatchJobRequest request;
    request.set_id(id);
    // After a broken stream, from the event after the last one handled: the
    // server sends what was missed, once (its events are numbered on disk).
    if (last > 0) request.set_from_sequence(last + 1);
    std::unique_ptr<grpc::ClientReader<v1::JobEvent>> reader =
        connection.stub().WatchJob(&context, request);
    v1::JobEvent event;
    while (reader->Read(&event)) {
      down = false;
      // A state event repeats the number of the event it follows; anything
      // else at or below `last` was handled on the previous stream.
      if (event.sequence() <= last && !(event.has_job() && event.sequence() == last)) continue;
      if (event.has_job() && event.sequence() == last && job && event.job().state() == job->state())
        continue;
      last = std::max(last, event.sequence());
      printer.event(event);
      if (event.has_job()) job = event.job();
      if (!event.has_snapshot() || options.snapshot_dir.empty()) continue;
      std::optional<AssembledSnapshot> snapshot;
      try {
        snapshot = assembler.add(event.snapshot());
      } catch (const SnapshotError& e) {
        printer.warn(std::string(e.what()) + "; not written");
        continue;
      }
      if (!snapshot) continue;
      try {
        const auto path = write_snapshot(options.snapshot_dir, *snapshot);
        printer.message("snapshot frame " + std::to_string(snapshot->frame) + " -> " + path.string());
      } catch (const std::exception& e) {
        printer.finish();
        context.TryCancel();
        reader->Finish();
        throw Failure(kExitOther, e.what());
      }
    }
    grpc::Status status = reader->Finish();
    if (status.ok()) break;
    // The server went away (a restart): watch again, for up to 10 minutes.
    if (status.error_code() != grpc::StatusCode::UNAVAILABLE || !options.reconnect) {
      printer.finish();
      throw RpcFailure(std::move(status));
    }
    const auto now = std::chrono::steady_clock::now();
    if (!down) {
      down = true;
      down_since = now;
      printer.warn(status.error_message() + "; watching again from event " + std::to_string(last + 1));
    } else if (now - down_since > std::chrono::minutes(10)) {
      printer.finish();
      throw RpcFailure(std::move(status));
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  printer.finish();
  if (!options.snapshot_dir.empty()) {
    for (const std::string& frame : assembler.incomplete())
      std::fprintf(stderr, "granflow: snapshot %s incomplete, not written\n", frame.c_str());
  }

  if (!job) throw Failure(kExitOther, "the stream of job " + id + " ended without its state");
  const std::string state = v1::JobState_Name(job->state());
  switch (job->state()) {
    case v1::SUCCEEDED:
      return kExitOk;
    case v1::FAILED:
    case v1::CANCELLED:
      std::fprintf(stderr, "granflow: job %s %s%s%s\n", id.c_str(), state.c_str(),
                   job->error().empty() ? "" : ": ", job->error().c_str());
      return kExitJobFailed;
    default:
      throw Failure(kExitOther, "the stream of job " + id + " ended while it was " + state +
                                    "; watch it again");
  }
}

// ---- the other commands ----

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw Failure(kExitUsage, "cannot read scene file '" + path + "': " + std::strerror(errno));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Failure(kExitUsage, "cannot read scene file '" + path + "'");
  return text.str();
}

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
  if (!job.slurm_job_id().empty()) row("slurm job", job.slurm_job_id());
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
  const std::string name = grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
  std::printf("%s\n", name.c_str());
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING ? kExitOk
                                                                             : kExitJobFailed;
}

// Downloads one result file of job `id` to `path` (verified: fetch.hpp).
FetchedFile download(Connection& connection, const std::string& id, const std::string& file,
                     const std::filesystem::path& path) {
  ResultFile out(path);
  grpc::ClientContext context;  // no deadline: large files take as long as they take
  connection.prepare(context);
  v1::FetchResultRequest request;
  request.set_id(id);
  request.set_file(file);
  std::unique_ptr<grpc::ClientReader<v1::ResultChunk>> reader =
      connection.stub().FetchResult(&context, request);
  v1::ResultChunk chunk;
  while (reader->Read(&chunk)) {
    try {
      out.add(chunk);
    } catch (const FetchError&) {
      context.TryCancel();
      reader->Finish();
      throw;
    }
  }
  grpc::Status status = reader->Finish();
  if (!status.ok()) throw RpcFailure(std::move(status));
  out.commit();
  return {path.filename().string(), out.bytes(), out.sha256()};
}

int fetch(const Invocation& inv) {
  Connection connection(inv.global);
  const FetchedFile f = download(connection, inv.job_id, inv.file, inv.output_path);
  std::printf("%s: %llu bytes, sha256 %s\n", inv.output_path.c_str(),
              static_cast<unsigned long long>(f.bytes), f.sha256.c_str());
  return kExitOk;
}

// suggest-dt: 'key value' lines, numbers with full precision.
int suggest_dt(Invocation& inv) {
  read_scene(inv);
  v1::SuggestTimeStepRequest request = inv.suggest;
  if (inv.submit.has_scene()) *request.mutable_scene() = inv.submit.scene();
  else *request.mutable_preset() = inv.submit.preset();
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

// ---- study (client/study.hpp) ----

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
      throw Failure(kExitOther, "the server sent the page token '" + page.next_page_token() + "' twice");
    request.set_page_token(page.next_page_token());
  }
  // A server without request_id_prefix sends every job: study_jobs keeps the study's.
  return study_jobs(name, jobs);
}

std::vector<StudyJob> find_study_or_fail(Connection& connection, const std::string& name) {
  std::vector<StudyJob> jobs = find_study(connection, name);
  if (jobs.empty())
    throw Failure(kExitNotFound, "study '" + name + "': no jobs on this server (granflow study submit " +
                                     name + " ...)");
  return jobs;
}

int study_submit(Invocation& inv) {
  StudyPlan plan;
  plan.name = inv.study_name;
  plan.presets = inv.study_presets;
  plan.seeds = inv.study_seeds;
  plan.common = inv.submit;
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
  for (const v1::SubmitJobRequest& r : requests) {
    v1::Job job;
    try {
      job = connection.call(&v1::Granflow::Stub::SubmitJob, r);
    } catch (const RpcFailure& e) {
      if (e.status().error_code() != grpc::StatusCode::INVALID_ARGUMENT ||
          !std::string_view(e.what()).starts_with("request_id:"))
        throw;
      throw RpcFailure(grpc::Status(
          e.status().error_code(),
          std::string(e.what()) + " (study '" + plan.name +
              "' was submitted before with other settings; keep them, or name another study)"));
    }
    const std::optional<StudyMember> m = study_member(plan.name, r.request_id());
    std::printf("%s seed %llu: %s %s (%s)\n", m->key.c_str(), static_cast<unsigned long long>(m->seed),
                job.id().c_str(), v1::JobState_Name(job.state()).c_str(),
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
  if (std::ifstream in(dir / "study.json"); in) {
    std::ostringstream text;
    text << in.rdbuf();
    recorded = study_manifest_files(text.str());
  }
  // A file fetched before for this job, still there with its SHA-256, is kept.
  auto kept = [&](const std::string& id, bool summary, const std::string& name) -> std::optional<FetchedFile> {
    for (const RecordedFiles& r : recorded) {
      const std::optional<FetchedFile>& f = summary ? r.summary : r.result;
      if (r.job_id == id && f && f->name == name && file_sha256(dir / name) == f->sha256) return f;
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
    const FetchedFile f = download(connection, j.job.id(), summary ? "summary" : "", dir / name);
    std::printf("%s: %llu bytes, sha256 %s\n", name.c_str(),
                static_cast<unsigned long long>(f.bytes), f.sha256.c_str());
    return f;
  };
  std::vector<FetchedJob> fetched;
  for (const StudyJob& j : jobs) fetched.push_back({j, std::nullopt, std::nullopt});
  const double now = static_cast<double>(std::time(nullptr));
  int missing = 0;
  for (FetchedJob& f : fetched) {
    if (f.job.job.state() != v1::SUCCEEDED) {
      ++missing;
      std::printf("%s: %s, nothing to fetch\n", f.job.member.file_stem().c_str(),
                  v1::JobState_Name(f.job.job.state()).c_str());
      continue;
    }
    f.summary = get(f.job, true);
    if (inv.study_full) f.result = get(f.job, false);
    // After each job, so that an interrupted fetch keeps what it has.
    write_manifest(dir, study_manifest_json(inv.study_name, inv.global.server, now, fetched));
  }
  write_manifest(dir, study_manifest_json(inv.study_name, inv.global.server, now, fetched));
  std::printf("%s: %zu of %zu jobs fetched\n", (dir / "study.json").string().c_str(),
              fetched.size() - static_cast<std::size_t>(missing), fetched.size());
  if (missing > 0) {
    std::fprintf(stderr, "granflow: study %s: %d of %zu jobs have not succeeded (yet)\n",
                 inv.study_name.c_str(), missing, fetched.size());
    return kExitJobFailed;
  }
  return kExitOk;
}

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
    // TLS and identity from the environment, where no flag gave them.
    for (auto [value, name] : {std::pair{&inv.global.tls_ca, "GRANFLOW_TLS_CA"},
                               std::pair{&inv.global.tls_cert, "GRANFLOW_TLS_CERT"},
                               std::pair{&inv.global.tls_key, "GRANFLOW_TLS_KEY"},
                               std::pair{&inv.global.token_file, "GRANFLOW_TOKEN_FILE"},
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
