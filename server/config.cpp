#include "config.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

namespace granflow::server {
namespace {

// Engines report at least every 2 s (kProgressSeconds): a stall timeout below
// that kills engines that are working.
constexpr double kMinStallTimeout = 2.0;

struct Setting {
  const char* flag;
  const char* env;
  const char* help;
  std::function<void(Config&, const std::string& name, const std::string& value)> set;
  bool takes_value = true;  // else a switch: the flag alone, or its variable set to 1/true
};

double parse_non_negative(const std::string& name, const std::string& v) {
  errno = 0;
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || errno != 0 || !(x >= 0.0) || !std::isfinite(x))
    throw std::invalid_argument(name + ": expected a number >= 0, got '" + v + "'");
  return x;
}

bool parse_switch(const std::string& name, const std::string& v) {
  if (v == "1" || v == "true" || v == "yes") return true;
  if (v == "0" || v == "false" || v == "no" || v.empty()) return false;
  throw std::invalid_argument(name + ": expected 1 or 0, got '" + v + "'");
}

std::int64_t parse_int(const std::string& name, const std::string& v, std::int64_t min,
                       std::int64_t max = std::numeric_limits<std::int64_t>::max()) {
  errno = 0;
  char* end = nullptr;
  const long long x = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0' || errno != 0)
    throw std::invalid_argument(name + ": expected an integer, got '" + v + "'");
  if (x < min)
    throw std::invalid_argument(name + ": must be at least " + std::to_string(min) + ", got " + v);
  if (x > max)
    throw std::invalid_argument(name + ": must be at most " + std::to_string(max) + ", got " + v);
  return x;
}

// An int setting: bounded so that the int it becomes holds it.
int parse_count(const std::string& name, const std::string& v, int min) {
  return static_cast<int>(parse_int(name, v, min, std::numeric_limits<int>::max()));
}

double parse_positive(const std::string& name, const std::string& v) {
  errno = 0;
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || errno != 0)
    throw std::invalid_argument(name + ": expected a number, got '" + v + "'");
  if (!(x > 0.0)) throw std::invalid_argument(name + ": must be > 0, got " + v);
  return x;
}

const std::vector<Setting>& settings() {
  static const std::vector<Setting> s = {
      {"--listen", "GRANFLOW_LISTEN", "address to serve on, HOST:PORT (port 0: any free port)",
       [](Config& c, const std::string&, const std::string& v) { c.listen = v; }},
      {"--data-dir", "GRANFLOW_DATA_DIR", "journal (journal.sqlite) and job directories (jobs/ID/)",
       [](Config& c, const std::string&, const std::string& v) { c.data_dir = v; }},
      {"--jobs-dir", "GRANFLOW_JOBS_DIR",
       "where the job directories are (default DATA_DIR/jobs); with --executor slurm, a "
       "directory on the filesystem the server and the nodes share (the journal stays in "
       "--data-dir: SQLite wants a local disk)",
       [](Config& c, const std::string&, const std::string& v) { c.jobs_dir = v; }},
      {"--max-concurrent", "GRANFLOW_MAX_CONCURRENT",
       "jobs running at once (default 1); with --executor slurm, jobs handed to Slurm at once",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_concurrent = parse_count(n, v, 1);
       }},
      {"--threads-per-job", "GRANFLOW_THREADS_PER_JOB",
       "engine threads per job, and the most a job may ask (default cores / max-concurrent)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.threads_per_job = parse_count(n, v, 1);
       }},
      {"--max-queued", "GRANFLOW_MAX_QUEUED",
       "queued jobs beyond which a submit is RESOURCE_EXHAUSTED (default 100)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_queued = parse_count(n, v, 1);
       }},
      {"--max-grains", "GRANFLOW_MAX_GRAINS", "most grains in one job (default 2000000)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_grains = parse_int(n, v, 1);
       }},
      {"--max-steps", "GRANFLOW_MAX_STEPS",
       "most time steps in one job, settling (at its limit) and flow (default 2e9)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_steps = parse_int(n, v, 1);
       }},
      {"--max-output-bytes", "GRANFLOW_MAX_OUTPUT_BYTES",
       "largest result file, estimated at submit and enforced while running (default 64 GiB)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_output_bytes = parse_int(n, v, 1);
       }},
      {"--max-memory-bytes", "GRANFLOW_MAX_MEMORY_BYTES",
       "most memory one engine may need, estimated at submit; each engine runs under an "
       "address-space limit derived from its estimate (default 16 GiB)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_memory_bytes = parse_int(n, v, 1);
       }},
      {"--checkpoint-interval", "GRANFLOW_CHECKPOINT_INTERVAL",
       "simulated time between checkpoints of a running job [sqrt(d_p/g)] (default 10)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.checkpoint_interval = parse_positive(n, v);
       }},
      {"--shutdown-deadline", "GRANFLOW_SHUTDOWN_DEADLINE",
       "seconds SIGTERM waits for running jobs to checkpoint before killing them (default 30)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.shutdown_deadline = parse_positive(n, v);
       }},
      {"--retention-days", "GRANFLOW_RETENTION_DAYS",
       "remove the files of jobs finished this many days ago (their records stay; 0: keep "
       "them for ever, the default)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.retention_days = parse_non_negative(n, v);
       }},
      {"--stall-timeout", "GRANFLOW_STALL_TIMEOUT",
       "seconds without a report after which an engine is killed and its job resumed once "
       "from its checkpoint, then failed (0: never; default 300; engines report at least "
       "every 2 s)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.stall_timeout = parse_non_negative(n, v);
         if (c.stall_timeout != 0.0 && c.stall_timeout < kMinStallTimeout)
           throw std::invalid_argument(
               n + ": " + v +
               " s is shorter than the engines' 2 s between reports; give 0 "
               "(never) or at least " +
               std::to_string(static_cast<int>(kMinStallTimeout)) + " s");
       }},
      {"--engine", "GRANFLOW_ENGINE",
       "path of granflow-engine (default: beside the server, or ../engine/ in the build tree)",
       [](Config& c, const std::string&, const std::string& v) { c.engine = v; }},
      {"--max-ranks-per-job", "GRANFLOW_MAX_RANKS_PER_JOB",
       "the most MPI ranks a job may ask (default 1: every job one process); above 1 needs "
       "granflow-engine-mpi and mpiexec",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_ranks_per_job = parse_count(n, v, 1);
       }},
      {"--engine-mpi", "GRANFLOW_ENGINE_MPI",
       "path of granflow-engine-mpi, for jobs over ranks (default: beside the engine)",
       [](Config& c, const std::string&, const std::string& v) { c.engine_mpi = v; }},
      {"--mpiexec", "GRANFLOW_MPIEXEC", "path of mpiexec, for jobs over ranks (default: in PATH)",
       [](Config& c, const std::string&, const std::string& v) { c.mpiexec = v; }},
      {"--log-level", "GRANFLOW_LOG_LEVEL", "trace, debug, info, warn, error (default info)",
       [](Config& c, const std::string& n, const std::string& v) {
         static const char* levels[] = {"trace", "debug",    "info", "warn",
                                        "error", "critical", "off"};
         for (const char* l : levels)
           if (v == l) {
             c.log_level = v;
             return;
           }
         throw std::invalid_argument(n + ": unknown level '" + v +
                                     "' (trace, debug, info, warn, error, critical, off)");
       }},
      {"--port-file", "GRANFLOW_PORT_FILE", "file to write the bound port into once serving",
       [](Config& c, const std::string&, const std::string& v) { c.port_file = v; }},
      {"--executor", "GRANFLOW_EXECUTOR",
       "where jobs run: local (child processes of the server, the default) or slurm (one "
       "Slurm batch job each; --jobs-dir on a filesystem the nodes share)",
       [](Config& c, const std::string& n, const std::string& v) {
         if (v != "local" && v != "slurm")
           throw std::invalid_argument(n + ": '" + v + "' is neither local nor slurm");
         c.executor = v;
       }},
      {"--slurm-partition", "GRANFLOW_SLURM_PARTITION", "sbatch --partition (default: Slurm's)",
       [](Config& c, const std::string&, const std::string& v) { c.slurm.partition = v; }},
      {"--slurm-account", "GRANFLOW_SLURM_ACCOUNT", "sbatch --account",
       [](Config& c, const std::string&, const std::string& v) { c.slurm.account = v; }},
      {"--slurm-qos", "GRANFLOW_SLURM_QOS", "sbatch --qos",
       [](Config& c, const std::string&, const std::string& v) { c.slurm.qos = v; }},
      {"--slurm-time", "GRANFLOW_SLURM_TIME",
       "sbatch --time of each allocation (e.g. 2:00:00); a longer run goes on over several, "
       "from its checkpoints (default: the partition's limit)",
       [](Config& c, const std::string&, const std::string& v) { c.slurm.time_limit = v; }},
      {"--slurm-options", "GRANFLOW_SLURM_OPTIONS",
       "more sbatch options, separated by spaces (e.g. '--constraint=avx512 --exclusive')",
       [](Config& c, const std::string&, const std::string& v) {
         c.slurm.extra.clear();
         std::istringstream words(v);
         for (std::string w; words >> w;) c.slurm.extra.push_back(w);
       }},
      {"--slurm-signal-lead", "GRANFLOW_SLURM_SIGNAL_LEAD",
       "seconds before an allocation's time limit at which the engine is told to checkpoint "
       "and stop (it then requeues itself; default 120)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.slurm.signal_lead = parse_count(n, v, 1);
       }},
      {"--slurm-poll", "GRANFLOW_SLURM_POLL",
       "seconds between Slurm state queries of a run while it sends no report (default 2)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.slurm.poll = parse_positive(n, v);
       }},
      {"--slurm-bin-dir", "GRANFLOW_SLURM_BIN_DIR",
       "where sbatch, scancel and scontrol are (default: PATH)",
       [](Config& c, const std::string&, const std::string& v) { c.slurm.bin_dir = v; }},
      {"--tls-cert", "GRANFLOW_TLS_CERT", "server certificate (PEM; with --tls-key): serve TLS",
       [](Config& c, const std::string&, const std::string& v) { c.tls_cert = v; }},
      {"--tls-key", "GRANFLOW_TLS_KEY", "the server certificate's private key (PEM)",
       [](Config& c, const std::string&, const std::string& v) { c.tls_key = v; }},
      {"--tls-client-ca", "GRANFLOW_TLS_CLIENT_CA",
       "CA certificates (PEM) that sign client certificates: verify them (mutual TLS); a "
       "certificate's subject CN names its account (--token-file 'cert' lines)",
       [](Config& c, const std::string&, const std::string& v) { c.tls_client_ca = v; }},
      {"--token-file", "GRANFLOW_TOKEN_FILE",
       "accounts: 'token <sha256> <user> <user|admin>' and 'cert <CN> <user> <user|admin>' "
       "lines; reloaded on SIGHUP (make tokens with: granflow-server make-token USER ROLE "
       "--token-file FILE)",
       [](Config& c, const std::string&, const std::string& v) { c.token_file = v; }},
      {"--insecure", "GRANFLOW_INSECURE",
       "serve a non-loopback address without TLS or without authentication (anyone who reaches "
       "the port can act on every job; logged as a warning)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.insecure = parse_switch(n, v);
       },
       false},
      {"--health-listen", "GRANFLOW_HEALTH_LISTEN",
       "a second address serving only grpc.health.v1, in plaintext and without auth, for "
       "probes that cannot do TLS (Kubernetes' gRPC probe)",
       [](Config& c, const std::string&, const std::string& v) { c.health_listen = v; }},
      {"--max-queued-per-user", "GRANFLOW_MAX_QUEUED_PER_USER",
       "queued jobs one user may have (0: no quota; default 20)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_queued_per_user = parse_count(n, v, 0);
       }},
      {"--max-storage-per-user", "GRANFLOW_MAX_STORAGE_PER_USER",
       "bytes one user's jobs may keep, whatever their state: their files, their requests in "
       "the journal, and the estimates of the unfinished ones' results (0: no quota)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_storage_per_user = parse_int(n, v, 0);
       }},
      {"--max-fetches-per-user", "GRANFLOW_MAX_FETCHES_PER_USER",
       "FetchResult streams one user (or, without accounts, everyone) may have open at once "
       "(default 4); beyond, RESOURCE_EXHAUSTED",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_fetches_per_user = parse_count(n, v, 1);
       }},
      {"--max-watches-per-user", "GRANFLOW_MAX_WATCHES_PER_USER",
       "WatchJob streams one user may have open at once (default 4096; each costs no thread, its "
       "events a few kB)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_watches_per_user = parse_count(n, v, 1);
       }},
      {"--bed-cache", "GRANFLOW_BED_CACHE",
       "the settled-bed cache: jobs whose scenes settle alike (the presets of a study at one "
       "depth and fill seed) settle the bed once and reuse it, results bit for bit the same "
       "(default: beside the jobs directory, JOBS_DIR/../beds; with --executor slurm on the "
       "filesystem the nodes share)",
       [](Config& c, const std::string&, const std::string& v) { c.bed_cache = v; }},
      {"--bed-cache-bytes", "GRANFLOW_BED_CACHE_BYTES",
       "bytes of beds the cache keeps, the least recently used removed first (default 4 GiB; "
       "0: no cache)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.bed_cache_bytes = parse_int(n, v, 0);
       }},
      {"--max-summaries", "GRANFLOW_MAX_SUMMARIES",
       "summaries (FetchResult file summary) made at once, server-wide, each a granflow-engine "
       "process; one user's wait only behind their own and these (default 2)",
       [](Config& c, const std::string& n, const std::string& v) {
         c.max_summaries = parse_count(n, v, 1);
       }},
  };
  return s;
}

// The first PATH directory holding an executable `name`; empty if none.
std::string find_in_path(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::string dirs = path ? path : "/usr/bin:/bin";
  for (std::size_t at = 0; at <= dirs.size();) {
    const std::size_t end = std::min(dirs.find(':', at), dirs.size());
    const std::string dir = dirs.substr(at, end - at);
    if (!dir.empty() && ::access((dir + "/" + name).c_str(), X_OK) == 0) return dir + "/" + name;
    at = end + 1;
  }
  return {};
}

// The directory of this executable, from /proc/self/exe.
std::string own_directory() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return ".";
  std::string p(buf, static_cast<std::size_t>(n));
  const auto slash = p.rfind('/');
  return slash == std::string::npos ? "." : p.substr(0, slash);
}

}  // namespace

Config parse_config(int argc, char** argv, bool* help) {
  Config c;
  *help = false;
  for (const Setting& s : settings())
    if (const char* v = std::getenv(s.env)) s.set(c, s.env, v);
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      *help = true;
      return c;
    }
    std::string value;
    bool have_value = false;
    if (const auto eq = a.find('='); a.rfind("--", 0) == 0 && eq != std::string::npos) {
      value = a.substr(eq + 1);
      a = a.substr(0, eq);
      have_value = true;
    }
    const Setting* found = nullptr;
    for (const Setting& s : settings())
      if (a == s.flag) found = &s;
    if (!found) throw std::invalid_argument(a + ": unknown option (see --help)");
    if (!found->takes_value) {
      found->set(c, a, have_value ? value : "1");
      continue;
    }
    if (!have_value) {
      if (i + 1 >= argc) throw std::invalid_argument(a + ": needs a value");
      value = argv[++i];
    }
    found->set(c, a, value);
  }
  if (c.threads_per_job == 0) {
    const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
    c.threads_per_job = std::max(1, static_cast<int>(cores) / c.max_concurrent);
  }
  // Absolute: a Slurm job starts in its directory, wherever the server runs.
  c.jobs_dir = std::filesystem::absolute(c.jobs_dir.empty() ? c.data_dir + "/jobs" : c.jobs_dir)
                   .lexically_normal()
                   .string();
  if (c.bed_cache.empty())
    c.bed_cache = (std::filesystem::path(c.jobs_dir).parent_path() / "beds").string();
  c.bed_cache = std::filesystem::absolute(c.bed_cache).lexically_normal().string();
  if (c.engine.empty()) {
    // Installed side by side; in the build tree, server/ beside engine/.
    const std::string dir = own_directory();
    c.engine = dir + "/granflow-engine";
    if (::access(c.engine.c_str(), X_OK) != 0 &&
        ::access((dir + "/../engine/granflow-engine").c_str(), X_OK) == 0)
      c.engine = dir + "/../engine/granflow-engine";
  }
  if (c.max_ranks_per_job > 1) {
    if (c.engine_mpi.empty())
      c.engine_mpi =
          (std::filesystem::path(c.engine).parent_path() / "granflow-engine-mpi").string();
    if (::access(c.engine_mpi.c_str(), X_OK) != 0)
      throw std::invalid_argument("--max-ranks-per-job " + std::to_string(c.max_ranks_per_job) +
                                  ": no granflow-engine-mpi at " + c.engine_mpi +
                                  " (--engine-mpi; build with -DGRANFLOW_MPI=ON)");
    if (c.mpiexec.empty()) c.mpiexec = find_in_path("mpiexec");
    if (c.mpiexec.empty() || ::access(c.mpiexec.c_str(), X_OK) != 0)
      throw std::invalid_argument(
          "--max-ranks-per-job " + std::to_string(c.max_ranks_per_job) + ": no mpiexec" +
          (c.mpiexec.empty() ? " in PATH" : " at " + c.mpiexec) +
          " (--mpiexec; apt-get install openmpi-bin)");
  }
  return c;
}

bool loopback_address(const std::string& listen) {
  if (listen.starts_with("unix:") || listen.starts_with("unix-abstract:")) return true;
  // host:port, [v6]:port: the host as the resolver gives it, as gRPC binds it.
  // Another scheme (dns:, ipv4:, vsock:) is taken as reaching other machines.
  const auto colon = listen.rfind(':');
  if (colon == std::string::npos || colon == 0) return false;
  std::string host = listen.substr(0, colon);
  if (host.starts_with("[") && host.ends_with("]")) host = host.substr(1, host.size() - 2);
  if (host.empty() || host.find_first_of("/[]") != std::string::npos) return false;
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  if (getaddrinfo(host.c_str(), nullptr, &hints, &found) != 0 || found == nullptr) return false;
  // Every address the name resolves to must be loopback: 127.0.0.0/8, ::1, or
  // an IPv4-mapped 127 address. A name resolving to any other is not.
  bool all = true;
  for (const addrinfo* a = found; a != nullptr; a = a->ai_next) {
    if (a->ai_family == AF_INET) {
      const auto* in = reinterpret_cast<const sockaddr_in*>(a->ai_addr);
      all = all && (ntohl(in->sin_addr.s_addr) >> 24) == 127;
    } else if (a->ai_family == AF_INET6) {
      const auto* in6 = reinterpret_cast<const sockaddr_in6*>(a->ai_addr);
      const bool mapped_127 =
          IN6_IS_ADDR_V4MAPPED(&in6->sin6_addr) && in6->sin6_addr.s6_addr[12] == 127;
      all = all && (IN6_IS_ADDR_LOOPBACK(&in6->sin6_addr) || mapped_127);
    } else {
      all = false;
    }
  }
  freeaddrinfo(found);
  return all;
}

std::string serving_policy_error(const Config& c) {
  if (c.tls_cert.empty() != c.tls_key.empty())
    return "--tls-cert and --tls-key go together";
  if (!c.tls_client_ca.empty() && !c.tls())
    return "--tls-client-ca: client certificates need TLS (--tls-cert and --tls-key)";
  if (c.insecure || loopback_address(c.listen)) return {};
  if (!c.tls() || !c.authenticated())
    return "--listen " + c.listen + " reaches other machines: serve it with TLS (--tls-cert, "
           "--tls-key) and authentication (--token-file or --tls-client-ca), or say --insecure "
           "to serve it without (anyone who reaches the port could then act on every job)";
  return {};
}

std::string config_help() {
  std::string out =
      "usage: granflow-server [OPTION VALUE]...\n"
      "       granflow-server make-token USER user|admin --token-file FILE\n"
      "Serves the granflow job API (granflow.v1.Granflow) with the gRPC health service and\n"
      "server reflection. Each option may also be set by its environment variable.\n\n";
  for (const Setting& s : settings()) {
    std::string left = std::string("  ") + s.flag + (s.takes_value ? "" : " (switch)");
    left.resize(std::max<std::size_t>(left.size() + 1, 26), ' ');
    std::string env = s.env;
    env.resize(std::max<std::size_t>(env.size() + 1, 31), ' ');
    out += left + env + s.help + "\n";
  }
  out +=
      "\nSIGTERM or SIGINT: health NOT_SERVING, no new submits, running jobs checkpoint\n"
      "and stop (they resume on the next start), exit within --shutdown-deadline.\n"
      "SIGHUP: read --token-file again.\n"
      "make-token: a new token for USER, printed once on stdout; its line (the token's\n"
      "SHA-256, never the token) appended to FILE, created mode 0600 if missing.\n";
  return out;
}

}  // namespace granflow::server
