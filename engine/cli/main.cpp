// granflow-engine: runs a scene file with the engine alone, no server.
//
//   granflow-engine run SCENE.json -o OUT.h5 [--threads N]
//   granflow-engine check SCENE.json       validate, print grains and time scales
//
// Exit codes: 0 success, 1 the run failed, 2 bad command line or scene.
#include <omp.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>

#include "granflow/h5md_writer.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/simulation.hpp"

using namespace granflow;

namespace {

int usage() {
  std::fprintf(stderr,
               "usage: granflow-engine run SCENE.json -o OUT.h5 [--threads N]\n"
               "       granflow-engine check SCENE.json\n");
  return 2;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw SceneError("", "cannot read scene file '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Observables observe(const Simulation& sim) {
  const Energies e = sim.energies();
  const ContactStats c = sim.contact_stats();
  return {{"kinetic_energy", e.kinetic()},
          {"translational_energy", e.translational},
          {"rotational_energy", e.rotational},
          {"elastic_energy", e.elastic},
          {"potential_energy", e.potential},
          {"contacts", static_cast<double>(c.contacts)},
          {"max_overlap_ratio", c.max_overlap_ratio}};
}

void print_time_scales(const Simulation& sim) {
  const TimeStepReport& r = sim.time_step_report();
  for (const PairTiming& p : r.pairs)
    spdlog::info("contact {}-{}: m_eff {:.4g}, t_c {:.4g}, undamped {:.4g}", p.a, p.b, p.m_eff,
                 p.t_c, p.t_limit);
  spdlog::info("time step {:.4g} (guard limit {:.4g} = {:.3g} x {:.4g})", r.dt, r.dt_max(),
               r.fraction, r.pairs.empty() ? 0.0 : r.pairs[r.shortest].t_limit);
}

int run(const std::string& scene_path, const std::string& out_path, int threads) {
  const std::string json = read_text(scene_path);
  Simulation sim(scene_from_json(json));
  if (threads > 0) omp_set_num_threads(threads);
  const Scene& scene = sim.scene();
  spdlog::info("scene '{}': {} grains, {} walls, law {}, friction {}, {} threads", scene.name,
               sim.grains().size(), scene.walls.size(),
               std::visit([](const auto& l) { return std::string(l.name); }, scene.contacts.default_law),
               sim.frictional() ? "on" : "off", omp_get_max_threads());
  print_time_scales(sim);

  const auto total = static_cast<std::int64_t>(std::llround(scene.run.duration / sim.dt()));
  const auto every =
      std::max<std::int64_t>(1, std::llround(scene.run.output_interval / sim.dt()));
  H5mdWriter out(out_path, scene.box, json);
  out.write_frame(sim.step_index(), sim.time(), sim.grains(), observe(sim));

  const auto t0 = std::chrono::steady_clock::now();
  while (sim.step_index() < total) {
    sim.advance(std::min(every, total - sim.step_index()));
    const Observables obs = observe(sim);
    out.write_frame(sim.step_index(), sim.time(), sim.grains(), obs);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double rate = static_cast<double>(sim.grains().size()) * sim.step_index() / wall;
    spdlog::info("t {:.4g} / {:.4g}  step {}  KE {:.4g}  max overlap {:.2e} d  {:.3g} particle-steps/s",
                 sim.time(), scene.run.duration, sim.step_index(), obs[0].second, obs.back().second,
                 rate);
  }
  const PhaseTimes& t = sim.phase_times();
  spdlog::info("done: {} steps, {} neighbour rebuilds; seconds in neighbour {:.2f}, force {:.2f}, "
               "integrate {:.2f}", sim.step_index(), sim.neighbor_rebuilds(), t.neighbor, t.force,
               t.integrate);
  std::printf("output: %s\n", out_path.c_str());
  return 0;
}

int check(const std::string& scene_path) {
  Simulation sim(load_scene_file(scene_path));
  spdlog::info("scene '{}' is valid: {} grains", sim.scene().name, sim.grains().size());
  print_time_scales(sim);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) return usage();
  const std::string cmd = argv[1], scene = argv[2];
  std::string out;
  int threads = 0;
  for (int a = 3; a < argc; ++a) {
    if ((!std::strcmp(argv[a], "-o") || !std::strcmp(argv[a], "--output")) && a + 1 < argc) {
      out = argv[++a];
    } else if (!std::strcmp(argv[a], "--threads") && a + 1 < argc) {
      threads = std::atoi(argv[++a]);
      if (threads < 1) {
        std::fprintf(stderr, "--threads: '%s' is not a positive integer\n", argv[a]);
        return 2;
      }
    } else {
      std::fprintf(stderr, "unknown argument '%s'\n", argv[a]);
      return usage();
    }
  }
  try {
    if (cmd == "run") {
      if (out.empty()) return usage();
      return run(scene, out, threads);
    }
    if (cmd == "check") return check(scene);
    return usage();
  } catch (const SceneError& e) {
    std::fprintf(stderr, "error in scene %s: %s\n", scene.c_str(), e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
