// granflow-server: the job server. See config.cpp (--help) for its settings
// and docs/server.md for how it keeps jobs.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <signal.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

#include "config.hpp"
#include "job_manager.hpp"
#include "journal.hpp"
#include "service.hpp"

using namespace granflow::server;

int main(int argc, char** argv) {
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
  spdlog::set_level(spdlog::level::from_str(config.log_level));

  // SIGTERM and SIGINT are taken by one thread (sigwait); every thread
  // started from here inherits the blocked mask. SIGPIPE is ignored.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  if (!std::filesystem::exists(config.engine)) {
    std::fprintf(stderr, "granflow-server: --engine: no engine at '%s'\n", config.engine.c_str());
    return 2;
  }
  try {
    std::filesystem::create_directories(config.data_dir + "/jobs");
    Journal journal(config.data_dir + "/journal.sqlite");
    JobManager jobs(config, journal);
    GranflowService service(jobs);

    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort(config.listen, grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&service);
    std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
    if (!server || port == 0) {
      std::fprintf(stderr, "granflow-server: --listen: cannot listen on '%s'\n",
                   config.listen.c_str());
      return 1;
    }
    jobs.start();
    grpc::HealthCheckServiceInterface* health = server->GetHealthCheckService();
    health->SetServingStatus(true);
    health->SetServingStatus("granflow.v1.Granflow", true);
    spdlog::info(
        "granflow-server listening on {} (port {}); data in {}; {} concurrent jobs x {} threads; "
        "engine {}",
        config.listen, port, config.data_dir, config.max_concurrent, config.threads_per_job,
        config.engine);
    if (!config.port_file.empty()) {
      const std::string tmp = config.port_file + ".tmp";
      std::ofstream(tmp) << port << "\n";
      std::filesystem::rename(tmp, config.port_file);
    }

    int sig = 0;
    sigwait(&stop_signals, &sig);
    const auto t0 = std::chrono::steady_clock::now();
    spdlog::info("{}: not serving; stopping intake, checkpointing running jobs (deadline {:.3g} s)",
                 sig == SIGTERM ? "SIGTERM" : "SIGINT", config.shutdown_deadline);
    health->SetServingStatus(false);
    health->SetServingStatus("granflow.v1.Granflow", false);
    // Most of the deadline goes to the engines; watchers and calls in flight
    // get what is left, at least a second.
    jobs.shutdown(0.8 * config.shutdown_deadline);
    const double spent =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double left = std::max(1.0, config.shutdown_deadline - spent);
    server->Shutdown(std::chrono::system_clock::now() +
                     std::chrono::milliseconds(static_cast<long>(1000 * left)));
    spdlog::info("granflow-server stopped in {:.2f} s",
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  } catch (const std::exception& e) {
    spdlog::critical("granflow-server: {}", e.what());
    return 1;
  }
  return 0;
}
