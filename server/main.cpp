// granflow-server: the job server. See config.cpp (--help) for its settings
// and docs/server.md for how it keeps jobs.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <fcntl.h>
#include <signal.h>
#include <unistd.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include "auth.hpp"
#include "config.hpp"
#include "grpc/health/v1/health.grpc.pb.h"
#include "job_manager.hpp"
#include "journal.hpp"
#include "service.hpp"

using namespace granflow::server;

namespace {

std::string read_pem(const std::string& flag, const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(flag + ": cannot read '" + path + "'");
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// The server's credentials: TLS with the certificate (and, with a client CA,
// client certificates verified: required when they are the only way in,
// requested when tokens are another), or plaintext.
std::shared_ptr<grpc::ServerCredentials> credentials(const Config& c) {
  if (!c.tls()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions o;
  o.pem_key_cert_pairs.push_back(
      {read_pem("--tls-key", c.tls_key), read_pem("--tls-cert", c.tls_cert)});
  if (!c.tls_client_ca.empty()) {
    o.pem_root_certs = read_pem("--tls-client-ca", c.tls_client_ca);
    o.client_certificate_request =
        c.token_file.empty() ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
                             : GRPC_SSL_REQUEST_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(o);
}

// Job directories the journal has no row for: the journal (or its WAL) was
// damaged, replaced or rolled back while the server was stopped. Serving on
// would show those jobs as never submitted; the server says so and stops.
std::string unknown_job_directories(const Journal& journal, const Config& config) {
  std::vector<std::string> ids;
  for (const auto& entry : std::filesystem::directory_iterator(config.jobs_dir))
    if (entry.is_directory()) ids.push_back(entry.path().filename().string());
  std::sort(ids.begin(), ids.end());
  const std::vector<std::string> unknown = journal.unknown(ids);
  if (unknown.empty()) return {};
  std::string list;
  for (std::size_t i = 0; i < unknown.size() && i < 10; ++i) list += (i ? ", " : "") + unknown[i];
  if (unknown.size() > 10) list += ", ...";
  return config.data_dir + "/journal.sqlite has no record of " + std::to_string(unknown.size()) +
         " of the " + std::to_string(ids.size()) + " job directories under " + config.jobs_dir +
         " (" + list +
         "): the journal or its WAL (journal.sqlite-wal) was damaged, replaced or rolled back "
         "while the server was stopped. Restore it from a backup, or move those directories out "
         "of it to serve the journal as it is";
}

// granflow-server make-token USER ROLE --token-file FILE
int make_token(int argc, char** argv) {
  std::string file;
  std::vector<std::string> words;  // USER ROLE
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--token-file" && i + 1 < argc) file = argv[++i];
    else if (a.rfind("--token-file=", 0) == 0) file = a.substr(13);
    else words.push_back(a);
  }
  const std::string user = words.size() == 2 ? words[0] : "",
                    role = words.size() == 2 ? words[1] : "";
  if (user.empty() || (role != "user" && role != "admin") || file.empty()) {
    std::fprintf(stderr, "usage: granflow-server make-token USER user|admin --token-file FILE\n");
    return 2;
  }
  // The server's own check of the token file's lines: a name it takes here,
  // it takes there.
  if (const std::string bad = user_name_error(user); !bad.empty()) {
    std::fprintf(stderr, "granflow-server make-token: USER: %s\n", bad.c_str());
    return 2;
  }
  const std::string token = new_token();
  const int fd = ::open(file.c_str(), O_WRONLY | O_APPEND | O_CREAT, 0600);
  if (fd < 0) {
    std::fprintf(stderr, "granflow-server make-token: cannot open '%s': %s\n", file.c_str(),
                 std::strerror(errno));
    return 1;
  }
  const std::string line = "token " + token_hash(token) + " " + user + " " + role + "\n";
  const bool ok = ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size());
  ::close(fd);
  if (!ok) {
    std::fprintf(stderr, "granflow-server make-token: cannot write '%s'\n", file.c_str());
    return 1;
  }
  std::printf("%s\n", token.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 1 && std::string(argv[1]) == "make-token") return make_token(argc, argv);
  Config config;
  try {
    bool help = false;
    config = parse_config(argc, argv, &help);
    if (help) {
      std::fputs(config_help().c_str(), stdout);
      return 0;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "granflow-server: %s\n", e.what());
    return 2;
  }
  if (const std::string refusal = serving_policy_error(config); !refusal.empty()) {
    std::fprintf(stderr, "granflow-server: %s\n", refusal.c_str());
    return 2;
  }
  spdlog::set_level(spdlog::level::from_str(config.log_level));

  // SIGTERM and SIGINT are taken by one thread (sigwait); every thread
  // started from here inherits the blocked mask. SIGPIPE is ignored.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  if (!std::filesystem::exists(config.engine)) {
    std::fprintf(stderr, "granflow-server: --engine: no engine at '%s'\n", config.engine.c_str());
    return 2;
  }
  try {
    std::filesystem::create_directories(config.jobs_dir);
    Accounts accounts(config.token_file, !config.tls_client_ca.empty());
    Journal journal(config.data_dir + "/journal.sqlite");
    if (const std::string damage = unknown_job_directories(journal, config); !damage.empty()) {
      spdlog::critical("granflow-server: {}", damage);
      return 1;
    }
    JobManager jobs(config, journal);
    GranflowService service(jobs, accounts);

    grpc::EnableDefaultHealthCheckService(true);
    // Made before reflection is switched on, so that the health-only server
    // (below) has grpc.health.v1 and nothing else: a builder takes the plugins
    // registered when it is constructed.
    grpc::ServerBuilder health_builder;
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort(config.listen, credentials(config), &port);
    builder.RegisterService(&service);
    std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
    if (!server || port == 0) {
      std::fprintf(stderr, "granflow-server: --listen: cannot listen on '%s'\n",
                   config.listen.c_str());
      return 1;
    }
    // --health-listen: a second server of grpc.health.v1 alone, plaintext and
    // without authentication, for probes that cannot do TLS. It registers no
    // service of its own: the default health service (enabled above for every
    // server built here) is its one health service, as it is the main
    // server's, and serving() below sets both.
    std::unique_ptr<grpc::Server> health_server;
    if (!config.health_listen.empty()) {
      int health_port = 0;
      health_builder.AddListeningPort(config.health_listen, grpc::InsecureServerCredentials(),
                                      &health_port);
      health_server = health_builder.BuildAndStart();
      if (!health_server || health_port == 0) {
        std::fprintf(stderr, "granflow-server: --health-listen: cannot listen on '%s'\n",
                     config.health_listen.c_str());
        return 1;
      }
      spdlog::info("grpc.health.v1 health only (plaintext) on {} (port {})", config.health_listen,
                   health_port);
    }
    if (!loopback_address(config.listen) && (!config.tls() || !config.authenticated()))
      spdlog::warn("--insecure: serving {} {}: anyone who reaches it can act on every job",
                   config.listen, !config.tls() ? "without TLS" : "without authentication");
    std::vector<grpc::HealthCheckServiceInterface*> healths = {server->GetHealthCheckService()};
    if (health_server) healths.push_back(health_server->GetHealthCheckService());
    for (grpc::HealthCheckServiceInterface* h : healths)
      if (h == nullptr) {
        spdlog::critical("granflow-server: a server was built without its health service");
        return 1;
      }
    auto serving = [&](bool yes) {
      for (grpc::HealthCheckServiceInterface* h : healths) {
        h->SetServingStatus(yes);
        h->SetServingStatus("granflow.v1.Granflow", yes);
      }
    };
    serving(true);
    // NOT_SERVING while the journal cannot be written (a full disk).
    jobs.on_health(serving);
    jobs.start();
    spdlog::info(
        "granflow-server listening on {} (port {}, {}, {}); data in {}; {} concurrent jobs x {} "
        "threads; engine {}",
        config.listen, port, config.tls() ? "TLS" : "plaintext",
        accounts.open() ? "no authentication"
                        : std::to_string(accounts.size()) + " accounts" +
                              (config.tls_client_ca.empty() ? "" : ", client certificates"),
        config.data_dir, config.max_concurrent, config.threads_per_job, config.engine);
    if (!config.port_file.empty()) {
      const std::string tmp = config.port_file + ".tmp";
      std::ofstream out(tmp, std::ios::trunc);
      out << port << "\n";
      std::error_code ec;
      if (out.flush()) std::filesystem::rename(tmp, config.port_file, ec);
      if (!out || ec)
        spdlog::error("--port-file {}: cannot write it ({})", config.port_file,
                      ec ? ec.message() : std::strerror(errno));
    }

    int sig = 0;
    for (;;) {
      sigwait(&stop_signals, &sig);
      if (sig != SIGHUP) break;
      try {
        accounts.reload();
        const int closed = service.revoke_stale_streams();
        spdlog::info("SIGHUP: {} accounts from {}; {} open streams of revoked credentials closed",
                     accounts.size(),
                     config.token_file.empty() ? "(no token file)" : config.token_file, closed);
      } catch (const std::exception& e) {
        spdlog::error("SIGHUP: {}; the accounts loaded before stay", e.what());
      }
    }
    const auto t0 = std::chrono::steady_clock::now();
    spdlog::info("{}: not serving; stopping intake, checkpointing running jobs (deadline {:.3g} s)",
                 sig == SIGTERM ? "SIGTERM" : "SIGINT", config.shutdown_deadline);
    jobs.on_health({});
    serving(false);
    // Most of the deadline goes to the engines; watchers and calls in flight
    // get what is left, at least a second.
    jobs.shutdown(0.8 * config.shutdown_deadline);
    const double spent =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double left = std::max(1.0, config.shutdown_deadline - spent);
    server->Shutdown(std::chrono::system_clock::now() +
                     std::chrono::milliseconds(static_cast<long>(1000 * left)));
    if (health_server) health_server->Shutdown(std::chrono::system_clock::now());
    spdlog::info("granflow-server stopped in {:.2f} s",
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  } catch (const std::exception& e) {
    spdlog::critical("granflow-server: {}", e.what());
    return 1;
  }
  return 0;
}
