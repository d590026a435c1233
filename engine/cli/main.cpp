// granflow-engine: runs a scene file with the engine alone, no server.
//
//   granflow-engine run SCENE.json -o OUT.h5 [--threads N]
//   granflow-engine run --preset NAME [--depth B] [--duration T] [--output-interval DT]
//                       [--seed S] -o OUT.h5 [--threads N]
//   granflow-engine check SCENE.json       validate, print grains and time scales
//   granflow-engine preset NAME [--depth B] [--duration T]   print the preset's scene JSON
//   granflow-engine presets                list the presets
//
// A channel scene runs its protocol: fill and settle with the slot closed,
// place the inserts, open the slot, then flow for run.duration (the output
// clock starts when the slot opens).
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

#include "granflow/channel.hpp"
#include "granflow/h5md_writer.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"
#include "granflow/simulation.hpp"

using namespace granflow;

namespace {

int usage() {
  std::fprintf(stderr,
               "usage: granflow-engine run SCENE.json -o OUT.h5 [--threads N]\n"
               "       granflow-engine run --preset NAME [--depth B] [--duration T]\n"
               "                           [--output-interval DT] [--seed S] -o OUT.h5 [--threads N]\n"
               "       granflow-engine check SCENE.json\n"
               "       granflow-engine preset NAME [--depth B] [--duration T]\n"
               "       granflow-engine presets\n");
  return 2;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw SceneError("", "cannot read scene file '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Observables observe(const Simulation& sim, const ChannelProtocol* channel) {
  const Energies e = sim.energies();
  const ContactStats c = sim.contact_stats();
  Observables out = {{"kinetic_energy", e.kinetic()},
          {"translational_energy", e.translational},
          {"rotational_energy", e.rotational},
          {"elastic_energy", e.elastic},
          {"potential_energy", e.potential},
          {"contacts", static_cast<double>(c.contacts)},
          {"max_overlap_ratio", c.max_overlap_ratio}};
  if (channel) {
    const double h = bed_height(sim);
    out.emplace_back("discharged_grains", static_cast<double>(channel->discharged()));
    out.emplace_back("discharged_mass", channel->discharged_mass());
    out.emplace_back("bed_height", h);
    // Bulk solids fraction: between 5 d_p above the plate and 5 d_p below the surface.
    out.emplace_back("bulk_solids_fraction", h > 12.0 ? slab_solids_fraction(sim, 5.0, h - 5.0) : 0.0);
  }
  return out;
}

void print_time_scales(const Simulation& sim) {
  const TimeStepReport& r = sim.time_step_report();
  for (const PairTiming& p : r.pairs)
    spdlog::info("contact {}-{}: m_eff {:.4g}, t_c {:.4g}, undamped {:.4g}", p.a, p.b, p.m_eff,
                 p.t_c, p.t_limit);
  spdlog::info("time step {:.4g} (guard limit {:.4g} = {:.3g} x {:.4g})", r.dt, r.dt_max(),
               r.fraction, r.pairs.empty() ? 0.0 : r.pairs[r.shortest].t_limit);
}

int run(const std::string& json, const std::string& out_path, int threads) {
  if (threads > 0) omp_set_num_threads(threads);
  Simulation sim(scene_from_json(json));
  const Scene& scene = sim.scene();
  spdlog::info("scene '{}': {} grains, {} walls{}, law {}, friction {}, {} threads", scene.name,
               sim.grains().size(), scene.walls.size(), scene.channel ? ", channel" : "",
               std::visit([](const auto& l) { return std::string(l.name); }, scene.contacts.default_law),
               sim.frictional() ? "on" : "off", omp_get_max_threads());
  print_time_scales(sim);

  const auto t0 = std::chrono::steady_clock::now();
  auto wall = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  std::unique_ptr<ChannelProtocol> channel;
  if (scene.channel) {
    channel = std::make_unique<ChannelProtocol>(sim);
    spdlog::info("settling: slot closed, until kinetic energy per grain < {:.3g} m g d",
                 scene.channel->settle_kinetic_energy);
    double next_log = 0.0;
    const SettleReport rep = channel->settle([&](const Simulation& s, double ke) {
      if (s.time() < next_log) return;
      next_log = s.time() + 5.0;
      spdlog::info("settle t {:.4g}  kinetic energy per grain {:.3g}  ({:.0f} s)", s.time(), ke, wall());
    });
    spdlog::info("settled after {:.4g}: bed height {:.2f} d_p, {} grains, kinetic energy per grain {:.3g} "
                 "< {:.3g}", rep.time, rep.bed_height, rep.grains, rep.kinetic_per_grain, rep.threshold);
    const std::size_t removed = channel->place_inserts();
    if (!scene.channel->inserts.empty())
      spdlog::info("placed {} inserts, removed {} grains; {} grains flow", scene.channel->inserts.size(),
                   removed, sim.grains().size());
    channel->open();
    spdlog::info("slot open: height {} periodic, flow for {:.4g}", scene.channel->height, scene.run.duration);
  }

  const auto total = static_cast<std::int64_t>(std::llround(scene.run.duration / sim.dt()));
  const auto every =
      std::max<std::int64_t>(1, std::llround(scene.run.output_interval / sim.dt()));
  H5mdWriter out(out_path, sim.scene().box, json);
  out.write_frame(sim.step_index(), sim.time(), sim.grains(), observe(sim, channel.get()));

  const double t_flow = wall();
  while (sim.step_index() < total) {
    sim.advance(std::min(every, total - sim.step_index()));
    const Observables obs = observe(sim, channel.get());
    out.write_frame(sim.step_index(), sim.time(), sim.grains(), obs);
    const double rate = static_cast<double>(sim.grains().size()) * sim.step_index() / (wall() - t_flow);
    spdlog::info("t {:.4g} / {:.4g}  step {}  KE {:.4g}  max overlap {:.2e} d{}  {:.3g} particle-steps/s",
                 sim.time(), scene.run.duration, sim.step_index(), obs[0].second, obs[6].second,
                 channel ? fmt::format("  discharged {}", channel->discharged()) : std::string(), rate);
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
  if (argc < 2) return usage();
  const std::string cmd = argv[1];
  std::string scene_path, out, preset;
  PresetOptions opts;
  int threads = 0;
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
    } else {
      std::fprintf(stderr, "unknown argument '%s'\n", argv[a]);
      return usage();
    }
  }
  const std::string what = !preset.empty() ? "preset " + preset : "scene " + scene_path;
  try {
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
      const std::string json =
          preset.empty() ? read_text(scene_path) : scene_to_json(preset_scene(preset, opts));
      return run(json, out, threads);
    }
    if (cmd == "check" && !scene_path.empty()) return check(scene_path);
    return usage();
  } catch (const SceneError& e) {
    std::fprintf(stderr, "error in %s: %s\n", what.c_str(), e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
