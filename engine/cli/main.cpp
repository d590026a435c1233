// granflow-engine: runs a scene file with the engine alone, no server.
//
//   granflow-engine run SCENE.json -o OUT.h5 [--threads N] [MEASUREMENT FLAGS]
//   granflow-engine run --preset NAME [--depth B] [--duration T] [--output-interval DT]
//                       [--seed S] -o OUT.h5 [--threads N] [MEASUREMENT FLAGS]
//   granflow-engine check SCENE.json       validate, print grains and time scales
//   granflow-engine summary RESULT.h5 -o SUMMARY.h5 [--frame-fields a,b,...]
//                                          the result without its particle frames
//                                          (granflow/h5_copy.hpp; the server's
//                                          FetchResult file "summary"), with only
//                                          the per-frame fields named (all by default)
//   granflow-engine preset NAME [--depth B] [--duration T]   print the preset's scene JSON
//   granflow-engine presets                list the presets
//   granflow-engine fields                 the scene's number fields, their defaults,
//                                          bounds and units (docs/scene-fields.md)
//
// A channel scene runs its protocol: fill and settle with the slot closed,
// place the inserts, open the slot, then flow for run.duration (the output
// clock starts when the slot opens). Every frame of the flow also records the
// paper's measurements (docs/measurements.md): the binned fields, their
// averages over windows, and the composition of the exit region, whose
// (n_l - n_s)(t) is fitted with b (1 - e^{-a t}) at the end, the free-surface
// angle on each side of the feed stream (per frame and per window), and the
// grains escaping the feed stream's edges (/escapes, every 10 steps).
// Which of them, and their settings (bin size, averaging window, exit
// region), are the scene's measure section (proto/granflow/v1/scene.proto).
// OUT.xdmf (and OUT.average.xdmf) beside OUT.h5 let ParaView open the file.
//
// Flags of run for a server that runs the engine as a child process:
//   --report-fd N          write granflow.v1.EngineReport messages to fd N, each
//                          preceded by its varint size (engine_report.proto):
//                          `started` once after assembly (or after a resume,
//                          resumed = true); `progress` at every settling check,
//                          every flow frame and at least every 2 s of wall time
//                          between; `snapshot` at every flow frame (with
//                          --snapshot-fields); `checkpointed` after each
//                          checkpoint is in place; `finished` at the end (ok; or
//                          the error; or interrupted). If writing fails (EPIPE:
//                          the reader died) reports stop and the run goes on.
//   --report-file PATH     the same reports appended to PATH, one whole report
//                          per write (for a server that follows the file on a
//                          shared filesystem: its Slurm executor); a report cut
//                          short at the end of PATH is cut off first.
//   --snapshot-fields a,b  binned fields sent in each snapshot, by their names
//                          under /fields in the file (ux, solids_fraction, ...)
//   --checkpoint PATH      where checkpoints go (PATH.tmp, fsync, rename: PATH
//                          always holds a whole one). Written every
//                          --checkpoint-interval T (simulated time, both phases:
//                          every round(T / dt) steps counted from the start of
//                          the run, so the schedule is the same in every attempt)
//                          and on SIGTERM / SIGINT.
//   --resume               continue from PATH if it exists (else start afresh,
//                          and say so): the output file is reopened and cut back
//                          to the checkpoint (frames written after it are
//                          dropped and recomputed). A run resumed with the same
//                          flags and thread count writes the same file, bit for
//                          bit, as a run never stopped (see "Checkpoints" below).
//   --partial-summary PATH after each checkpoint of the flow, the summary of
//                          the output as far as it is written (what `summary`
//                          makes of it, every per-frame field; PATH.tmp, then a
//                          rename), so that a reader can follow a long run
//                          without opening a file being written. Removed when
//                          the run ends complete. Needs --checkpoint.
//   --debug-stop-at-step N raise SIGSTOP after step N's work (tests use it to
//                          kill the engine at a known point).
//   --bed-cache DIR        the settled-bed cache of a channel scene (run/driver.hpp,
//                          "Settled beds"): reuse DIR/KEY.bed if another run
//                          settled this scene's bed, else settle it and store it
//                          there; reported as `bed` (reused, or stored). KEY is the
//                          SHA-256 of the scene as its settling sees it, this
//                          engine's binary, the threads and the checkpoint interval.
// SIGTERM or SIGINT: the engine writes a checkpoint (with --checkpoint) at
// the first step boundary where the last step rebuilt the neighbour lists
// (tens of steps while grains move; at most 5 s of wall time later, then at
// the next boundary), flushes the file, reports finished {interrupted} and
// exits with 75. Without --checkpoint it stops at the next step boundary.
//
// Checkpoints, resuming and the protocol are the run driver's
// (granflow/run/driver.hpp): a resumed run with the same flags and thread
// count writes the same file, bit for bit, as a run never stopped. A
// checkpoint of another scene (its measure section included) is refused
// (exit 2); a damaged one is an error (exit 1). An exclusive lock on
// PATH.lock, held while the run lives, keeps two engines off one checkpoint
// (a second waits up to 60 s for it, then fails). This file holds the command
// line; the reports are report.cpp's (ReportObserver: the driver's events as
// EngineReports).
//
// Exit codes: 0 success, 1 the run failed, 2 bad command line or scene,
// 3 the run went bad (the health check, granflow/health.hpp: a non-finite
// state, an overlap or an energy growth past run.health's bounds; the
// diagnostic names the step, the grains and the quantity, on stderr and in
// the finished report), 75 interrupted by SIGTERM or SIGINT (EX_TEMPFAIL;
// resumable with --resume when --checkpoint was given).
#include <fcntl.h>
#include <omp.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "granflow/h5_copy.hpp"
#include "granflow/run/driver.hpp"
#include "granflow/scene_fields.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/simulation.hpp"
#include "granflow/util/sha256.hpp"
#include "report.hpp"

#ifdef GRANFLOW_ENGINE_MPI
#include <mpi.h>
#include <sys/prctl.h>

#include "granflow/domain/mpi_ranks.hpp"
#endif

using namespace granflow;

namespace {

constexpr int kExitFailed = 1, kExitUsage = 2, kExitUnhealthy = 3;

int usage() {
  std::fprintf(
      stderr,
      "usage: granflow-engine run SCENE.json -o OUT.h5 [--threads N]\n"
      "       granflow-engine run --preset NAME [--depth B] [--duration T]\n"
      "                           [--output-interval DT] [--seed S] -o OUT.h5 [--threads N]\n"
      "       server flags of run: [--report-fd N | --report-file PATH] [--snapshot-fields "
      "a,b,...]\n"
      "                           [--checkpoint PATH [--checkpoint-interval T] [--resume]\n"
      "                            [--partial-summary PATH]] [--bed-cache DIR]\n"
      "       granflow-engine check SCENE.json\n"
      "       granflow-engine summary RESULT.h5 -o SUMMARY.h5 [--frame-fields a,b,...]\n"
      "       granflow-engine preset NAME [--depth B] [--duration T]\n"
      "       granflow-engine presets\n"
      "       granflow-engine fields\n");
  return 2;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw SceneError("", "cannot read scene file '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The run's flags: the driver's options and how reports leave the process.
struct CliRunOptions {
  run::Options run;
  int report_fd = -1;
  std::vector<measure::Field> snapshot_fields;
};

volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void on_stop_signal(int signal) { g_stop_signal = signal; }

void install_signal_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;  // writes and HDF5 calls carry on; the loop looks at the flag
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
#ifdef GRANFLOW_ENGINE_MPI
  // mpiexec passes SIGUSR1 on to every rank and stays to report their exit
  // (75); a SIGTERM it passes on too, but then exits 1 itself.
  sigaction(SIGUSR1, &sa, nullptr);
#endif
  // A reader of --report-fd that has gone must not kill the run (Reporter).
  std::signal(SIGPIPE, SIG_IGN);
}

// This process's rank and the ranks' count (granflow-engine-mpi; 0 and 1 in
// granflow-engine).
[[maybe_unused]] int g_rank = 0, g_ranks = 1;

// The settled-bed cache's key (run/driver.hpp, "Settled beds"): the SHA-256
// of the scene as its settling sees it, this engine (its binary's SHA-256),
// the threads and the ranks over more than one (the force sums' order: the
// settling is split over the ranks) and the checkpoint schedule (scheduled
// checkpoints rebuild the lists: part of every attempt's trajectory).
std::string bed_key(const std::string& json, const run::Options& run) {
  const int threads = run.threads > 0 ? run.threads : omp_get_max_threads();
  std::string text = settling_scene_json(json);
  text += "\nengine " + sha256_file("/proc/self/exe");
  text += "\nthreads " + std::to_string(threads);
  if (g_ranks > 1) text += "\nranks " + std::to_string(g_ranks);
  char interval[64];
  std::snprintf(interval, sizeof interval, "%.17g",
                run.checkpoint.empty() ? 0.0 : run.checkpoint_interval);
  text += "\ncheckpoint_interval " + std::string(interval) + "\n";
  return sha256_hex(text);
}

int run_scene(const std::string& json, const CliRunOptions& options) {
  cli::ReportObserver observer(options.report_fd, options.snapshot_fields, &g_stop_signal);
  Scene scene;
  try {
    scene = scene_from_json(json);
  } catch (const std::exception& e) {
    observer.finished(run::Finished{false, e.what(), false, nullptr});
    throw;
  }
  if (!options.snapshot_fields.empty() && !scene.channel)
    spdlog::warn("--snapshot-fields: a scene without a channel has no binned fields");
  run::Options run = options.run;
  if (!run.bed_cache.empty() && scene.channel) run.bed_key = bed_key(json, run);
#ifdef GRANFLOW_ENGINE_MPI
  domain::MpiRanks ranks(MPI_COMM_WORLD);
  run::Driver driver(std::move(scene), json, run, observer, &ranks);
#else
  run::Driver driver(std::move(scene), json, run, observer);
#endif
  const int code = driver.execute();
  if (code == 0 && g_rank == 0) {
    std::printf("output: %s\n", options.run.out_path.c_str());
    for (const std::string& p : driver.xdmf_paths()) std::printf("xdmf: %s\n", p.c_str());
    std::fflush(stdout);
  }
  return code;
}

int check(const std::string& scene_path) {
  Simulation sim(load_scene_file(scene_path));
  spdlog::info("scene '{}' is valid: {} grains", sim.scene().name, sim.grains().size());
  run::log_time_scales(sim);
  return 0;
}

}  // namespace

#ifdef GRANFLOW_ENGINE_MPI
// granflow-engine-mpi: the same commands; `run` under mpiexec splits the flow
// over the ranks (run/driver.hpp, "Over ranks"). Rank 0 writes the output,
// the checkpoints and the reports; the other ranks log warnings only. An
// error on one rank ends them all (MPI_Abort with the exit code).
int main_of_rank(int argc, char** argv);

int main(int argc, char** argv) {
  // mpiexec leaves its ranks running when it is killed (SIGKILL: a server's
  // kill, a node's OOM killer): each rank dies with it instead.
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);
  MPI_Init(&argc, &argv);
  MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_ranks);
  if (g_rank != 0) spdlog::set_level(spdlog::level::warn);
  const int code = main_of_rank(argc, argv);
  // A failure, or a stop, that not every rank saw ends them all; a rank
  // that ends well (or stopped) waits for the others, so that none exits
  // while rank 0 still writes (mpiexec ends the others when one exits
  // non-zero, 75 included). A run gone bad fails the health check on every
  // rank at the same check (the settling steps the same set on each, the
  // flow's check is the whole run's: DistributedRun::combine_health), so
  // they wait for rank 0's report of it too.
  if (code != 0 && code != run::kInterrupted && code != kExitUnhealthy && g_ranks > 1)
    MPI_Abort(MPI_COMM_WORLD, code);
  MPI_Barrier(MPI_COMM_WORLD);
  MPI_Finalize();
  return code;
}

int main_of_rank(int argc, char** argv) {
#else
int main(int argc, char** argv) {
#endif
  hdf5_no_close_at_exit();  // a failed write ends with its message, not a crash
  if (argc < 2) return usage();
  const std::string cmd = argv[1];
  std::string scene_path, out, preset;
  PresetOptions opts;
  CliRunOptions run_options;
  SummaryOptions summary_options;
  int& threads = run_options.run.threads;
  int a = 2;
  if (a < argc && argv[a][0] != '-') scene_path = argv[a++];
  auto number = [&](const char* flag, const char* text) {
    char* end = nullptr;
    const double v = std::strtod(text, &end);
    if (end == text || *end != '\0') {
      std::fprintf(stderr, "%s: '%s' is not a number\n", flag, text);
      std::exit(2);
    }
    return v;
  };
  auto positive = [&](const char* flag, const char* text) {
    const double v = number(flag, text);
    if (!(v > 0.0 && std::isfinite(v))) {
      std::fprintf(stderr, "%s: '%s' is not a positive number\n", flag, text);
      std::exit(2);
    }
    return v;
  };
  for (; a < argc; ++a) {
    const std::string flag = argv[a];
    const bool has_value = a + 1 < argc;
    if ((flag == "-o" || flag == "--output") && has_value) {
      out = argv[++a];
    } else if (flag == "--threads" && has_value) {
      threads = std::atoi(argv[++a]);
      if (threads < 1) {
        std::fprintf(stderr, "--threads: '%s' is not a positive integer\n", argv[a]);
        return 2;
      }
    } else if (flag == "--preset" && has_value) {
      preset = argv[++a];
    } else if (flag == "--depth" && has_value) {
      opts.depth = number("--depth", argv[++a]);
    } else if (flag == "--duration" && has_value) {
      opts.duration = number("--duration", argv[++a]);
    } else if (flag == "--output-interval" && has_value) {
      opts.output_interval = number("--output-interval", argv[++a]);
    } else if (flag == "--seed" && has_value) {
      opts.seed = static_cast<std::uint64_t>(number("--seed", argv[++a]));
    } else if (flag == "--bin-size" || flag == "--average-window" || flag == "--exit-region") {
      std::fprintf(stderr,
                   "%s: the measurements are the scene's now: set measure.fields.bin_size, "
                   "measure.averages.window or measure.exit {x0, x1, y0, y1} in the scene "
                   "(docs/measurements.md)\n",
                   flag.c_str());
      return 2;
    } else if ((flag == "--report-fd" || flag == "--report-file") && has_value && g_rank != 0) {
      ++a;  // rank 0 reports for every rank
    } else if (flag == "--report-fd" && has_value) {
      const double fd = number("--report-fd", argv[++a]);
      if (fd < 0 || fd != std::floor(fd) || fd > 1e6 ||
          ::fcntl(static_cast<int>(fd), F_GETFD) == -1) {
        std::fprintf(stderr, "--report-fd: '%s' is not an open file descriptor\n", argv[a]);
        return 2;
      }
      run_options.report_fd = static_cast<int>(fd);
    } else if (flag == "--report-file" && has_value) {
      try {
        run_options.report_fd = cli::open_report_file(argv[++a]);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 2;
      }
    } else if (flag == "--snapshot-fields" && has_value) {
      std::stringstream ss(argv[++a]);
      for (std::string name; std::getline(ss, name, ',');) {
        const auto it =
            std::find_if(measure::kAllFields.begin(), measure::kAllFields.end(),
                         [&](measure::Field f) { return measure::field_name(f) == name; });
        if (it == measure::kAllFields.end()) {
          std::string known;
          for (const measure::Field f : measure::kAllFields)
            known += (known.empty() ? "" : ", ") + std::string(measure::field_name(f));
          std::fprintf(stderr, "--snapshot-fields: no field '%s'; the fields are %s\n",
                       name.c_str(), known.c_str());
          return 2;
        }
        run_options.snapshot_fields.push_back(*it);
      }
    } else if (flag == "--frame-fields" && has_value) {
      std::stringstream ss(argv[++a]);
      for (std::string name; std::getline(ss, name, ',');) {
        if (name.empty()) {
          std::fprintf(stderr, "--frame-fields: an empty name in '%s'\n", argv[a]);
          return 2;
        }
        summary_options.frame_fields.push_back(name);
      }
      if (summary_options.frame_fields.empty()) {
        std::fprintf(stderr, "--frame-fields: no field named\n");
        return 2;
      }
    } else if (flag == "--checkpoint" && has_value) {
      run_options.run.checkpoint = argv[++a];
    } else if (flag == "--checkpoint-interval" && has_value) {
      run_options.run.checkpoint_interval = positive("--checkpoint-interval", argv[++a]);
    } else if (flag == "--resume") {
      run_options.run.resume = true;
    } else if (flag == "--partial-summary" && has_value) {
      run_options.run.partial_summary = argv[++a];
    } else if (flag == "--bed-cache" && has_value) {
      run_options.run.bed_cache = argv[++a];
    } else if (flag == "--debug-stop-at-step" && has_value) {
      run_options.run.debug_stop_at_step =
          static_cast<std::int64_t>(positive("--debug-stop-at-step", argv[++a]));
    } else {
      std::fprintf(stderr, "unknown argument '%s'\n", argv[a]);
      return usage();
    }
  }
  const std::string what = !preset.empty() ? "preset " + preset : "scene " + scene_path;
  try {
    if (cmd == "fields") {
      std::printf("%s", scene_fields_markdown().c_str());
      return 0;
    }
    if (cmd == "presets") {
      for (const std::string& name : preset_names()) std::printf("%s\n", name.c_str());
      return 0;
    }
    if (cmd == "preset") {
      if (scene_path.empty()) return usage();
      std::printf("%s\n", scene_to_json(preset_scene(scene_path, opts)).c_str());
      return 0;
    }
    if (cmd == "run") {
      if (out.empty() || scene_path.empty() == preset.empty()) return usage();
      if (run_options.run.checkpoint.empty() &&
          (run_options.run.resume || run_options.run.checkpoint_interval > 0.0 ||
           !run_options.run.partial_summary.empty())) {
        std::fprintf(
            stderr,
            "--resume, --checkpoint-interval and --partial-summary need --checkpoint PATH\n");
        return 2;
      }
      if (!run_options.run.partial_summary.empty() &&
          (run_options.run.partial_summary == out ||
           run_options.run.partial_summary == run_options.run.checkpoint)) {
        std::fprintf(stderr, "--partial-summary: the same path as -o or --checkpoint\n");
        return 2;
      }
      run_options.run.out_path = out;
      install_signal_handlers();
      const std::string json =
          preset.empty() ? read_text(scene_path) : scene_to_json(preset_scene(preset, opts));
      return run_scene(json, run_options);
    }
    if (cmd == "check" && !scene_path.empty()) return check(scene_path);
    if (cmd == "summary") {
      // scene_path is the result file here.
      if (scene_path.empty() || out.empty()) return usage();
      write_summary(scene_path, out, summary_options);
      return 0;
    }
    return usage();
  } catch (const SummaryRequestError& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitUsage;
  } catch (const SceneError& e) {
    std::fprintf(stderr, "error in %s: %s\n", what.c_str(), e.what());
    return kExitUsage;
  } catch (const run::UsageError& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitUsage;
  } catch (const HealthError& e) {
    // Over ranks every rank fails the same check: rank 0 says it.
    if (g_rank == 0) std::fprintf(stderr, "error in %s: %s\n", what.c_str(), e.what());
    return kExitUnhealthy;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitFailed;
  }
}
