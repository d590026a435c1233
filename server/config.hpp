// The server's settings, from flags and environment variables (a flag wins
// over its variable, the variable over the default). docs/server.md holds the
// table; `granflow-server --help` prints it.
#pragma once

#include <cstdint>
#include <string>

#include "slurm_executor.hpp"

namespace granflow::server {

struct Config {
  std::string listen = "127.0.0.1:50051";   // --listen, GRANFLOW_LISTEN (port 0: any free)
  std::string data_dir = "granflow-data";   // --data-dir, GRANFLOW_DATA_DIR
  std::string jobs_dir;  // --jobs-dir, GRANFLOW_JOBS_DIR (default DATA_DIR/jobs; absolute)
  int max_concurrent = 1;                   // --max-concurrent, GRANFLOW_MAX_CONCURRENT
  int threads_per_job = 0;  // --threads-per-job, GRANFLOW_THREADS_PER_JOB (0: cores / concurrent)
  int max_queued = 100;                     // --max-queued, GRANFLOW_MAX_QUEUED
  std::int64_t max_grains = 2000000;        // --max-grains, GRANFLOW_MAX_GRAINS
  std::int64_t max_steps = 2000000000;      // --max-steps, GRANFLOW_MAX_STEPS
  std::int64_t max_output_bytes = 64LL << 30;  // --max-output-bytes, GRANFLOW_MAX_OUTPUT_BYTES
  std::int64_t max_memory_bytes = 16LL << 30;  // --max-memory-bytes, GRANFLOW_MAX_MEMORY_BYTES
  double checkpoint_interval =
      10.0;  // --checkpoint-interval, GRANFLOW_CHECKPOINT_INTERVAL [sqrt(d_p/g)]
  double shutdown_deadline = 30.0;          // --shutdown-deadline, GRANFLOW_SHUTDOWN_DEADLINE [s]
  double stall_timeout = 300.0;  // --stall-timeout, GRANFLOW_STALL_TIMEOUT [s] (0: never)
  double retention_days = 0.0;   // --retention-days, GRANFLOW_RETENTION_DAYS (0: keep for ever)
  std::string engine;            // --engine, GRANFLOW_ENGINE (default: beside the server)
  // Runs over MPI ranks (a job's `ranks`): the most a job may ask (1: none),
  // granflow-engine-mpi (default: beside the engine) and mpiexec (default:
  // found in PATH).
  int max_ranks_per_job = 1;     // --max-ranks-per-job, GRANFLOW_MAX_RANKS_PER_JOB
  std::string engine_mpi;        // --engine-mpi, GRANFLOW_ENGINE_MPI
  std::string mpiexec;           // --mpiexec, GRANFLOW_MPIEXEC
  std::string log_level = "info";           // --log-level, GRANFLOW_LOG_LEVEL
  std::string port_file;                    // --port-file, GRANFLOW_PORT_FILE: write the bound port
  // Identity (auth.hpp): TLS, client certificates, tokens.
  std::string tls_cert, tls_key;            // --tls-cert, --tls-key: PEM files; TLS when given
  std::string tls_client_ca;                // --tls-client-ca: verify client certificates (mTLS)
  std::string token_file;                   // --token-file, GRANFLOW_TOKEN_FILE
  bool insecure = false;      // --insecure: serve a non-loopback address without TLS and auth
  std::string health_listen;  // --health-listen: plaintext grpc.health.v1 only (probes)
  int max_queued_per_user = 20;             // --max-queued-per-user (0: no quota)
  std::int64_t max_storage_per_user = 0;    // --max-storage-per-user [bytes] (0: no quota)
  int max_fetches_per_user = 4;             // --max-fetches-per-user: FetchResult streams at once
  int max_watches_per_user = 4096;          // --max-watches-per-user: WatchJob streams at once
  int max_summaries = 2;                    // --max-summaries: summaries made at once, server-wide
  // The settled-bed cache (engine --bed-cache): where, and how many bytes of
  // beds it keeps (the least recently used go first); 0: no cache.
  std::string bed_cache;                    // --bed-cache (default: JOBS_DIR/../beds)
  std::int64_t bed_cache_bytes = 4LL << 30; // --bed-cache-bytes

  // Where runs happen (executor.hpp): "local" child processes, or "slurm" batch jobs.
  std::string executor = "local";           // --executor, GRANFLOW_EXECUTOR
  SlurmSettings slurm;                      // --slurm-*, GRANFLOW_SLURM_*

  bool tls() const { return !tls_cert.empty(); }
  bool authenticated() const { return !token_file.empty() || !tls_client_ca.empty(); }
};

// Whether a --listen address reaches only this machine: a unix socket, or a
// host every address of which (as the resolver gives them, as gRPC binds
// them) is loopback: 127.0.0.0/8, ::1. A name is resolved, not read: a name
// that looks like 127.x but resolves elsewhere, or does not resolve, is not
// loopback; neither are 0.0.0.0, [::] and other schemes.
bool loopback_address(const std::string& listen);

// The refusal to serve a non-loopback address without TLS and authentication
// (unless --insecure); empty when the settings may serve. Also checks that
// the TLS files come in pairs.
std::string serving_policy_error(const Config& c);

// Parses argv and the environment. Throws std::invalid_argument naming the
// flag (or variable) and what is wrong. Sets *help when --help is given.
Config parse_config(int argc, char** argv, bool* help);

// The table of settings, for --help.
std::string config_help();

}  // namespace granflow::server
