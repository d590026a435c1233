// The granflow side of the peer benchmark (bench/peer/README.md): the paper's
// channel at a reduced depth, handed to LAMMPS and LIGGGHTS as one state, and
// granflow's own timed run from that same state.
//
//   bench_peer_state prepare --out DIR [--depth 5] [--variants no-insert,two-inserts-L15]
//                    [--settle-ke 1e-2] [--flow 10] [--window 0.5] [--threads 2]
//                    [--continue-steps 0] [--bed DIR/bed.data]
//     Settles the no-insert bed once (slot closed; written to DIR/bed.data, and
//     read back instead of settling with --bed), gives each variant a copy
//     of it, places that variant's inserts, opens the slot and flows for
//     --flow time units, printing the grains discharged in each window of
//     --window time units (steadiness: the first and second half of the flow
//     are compared). Then writes DIR/<variant>.data, a LAMMPS data file
//     (atom_style sphere: "id type diameter density x y z ix iy iz", and a
//     Velocities section "id vx vy vz wx wy wz") that LIGGGHTS 3.x reads too:
//     type 1 the large grains (d = 1), type 2 the small (d = 0.5), type 3 the
//     insert coating spheres (d = 1, fixed: the peers freeze them), positions
//     in granflow's frame (x in [0, 2W], y in [0, H), z in [0, B)), and
//     DIR/<variant>.meta (key = value: counts, the window statistics). With
//     --continue-steps S it then goes on S steps in memory (contact history
//     kept) and prints that run's discharge, a check on the restart below.
//
//   bench_peer_state run --data DIR/<variant>.data [--steps 5000] [--threads 1] [--skin 0.1]
//                    [--dump FILE]
//     Rebuilds the variant's channel from the data file alone (no contact
//     history, exactly what the peers start from), opens the slot, times
//     --steps steps and prints one line
//       RESULT grains=N fixed=M steps=S seconds=T discharged=D rebuilds=R threads=P skin=K
//              neighbor=TN force=TF integrate=TI listed=L touching=C
//     then, for the pair term, one line per thread of where its pair-loop time
//     went over the timed steps (ContactTerm::ThreadTimes, seconds)
//       THREAD t by_grain=.. pairs=.. wait=.. reactions=.. onto=.. kick=..
//     where T covers the steps only (TN, TF, TI: its neighbour, force and
//     integration phases), D counts the grains that left through the slot
//     during them, and L and C are the contacts listed (all terms, within the
//     skin) and touching at the end. One run per process, so that the driver's
//     /usr/bin/time sees this run's peak memory and nothing else. --dump writes
//     the final state of every grain, in the data file's order (for the
//     few-grain probes of bench/peer/probe.py).
//
// Restart: the engine builds a channel only through its fill protocol, so
// `run` builds the preset with the data file's grain counts (a random fill it
// then overwrites: every grain of a species has the same diameter and mass, so
// a grain of species s takes the state of any exported grain of species s),
// adds the coating spheres from the file with add_body (what
// place_inserts does, without removing grains: the exported bed has none
// left inside the inserts) and opens the slot. open() and add_body()
// each recompute the forces once, and each such evaluation advances the (empty
// at first) tangential springs by v_t dt: a difference of two time steps'
// worth of tangential displacement on the contacts present at the start,
// against the peers, whose setup does not advance their history.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/bodies.hpp"
#include "granflow/channel.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"
#include "peer_state.hpp"

using namespace granflow;
using namespace granflow::peer;

namespace {

// Copies the grain state of `from` into `to`, species by species (both hold
// the same number of grains of each species, of equal diameter and density).
void copy_grains(const Grains& from, Grains& to) {
  std::map<int, std::vector<std::size_t>> slots;
  for (std::size_t i = 0; i < to.size(); ++i) slots[to.species[i]].push_back(i);
  std::map<int, std::size_t> next;
  for (std::size_t i = 0; i < from.size(); ++i) {
    const std::size_t j = slots.at(from.species[i]).at(next[from.species[i]]++);
    to.set_position(j, from.position(i));
    to.set_velocity(j, from.velocity(i));
    to.set_angular_velocity(j, from.angular_velocity(i));
  }
}

// The insert coating of a simulation, if it has one.
const FixedSpheres* coating_of(const Simulation& sim) {
  for (const auto& t : sim.terms())
    if (t->name() == std::string(FixedSpheres::name)) {
      // Every StaticBodyTerm over FixedSpheres exposes geometry(); the law and
      // friction are those of the preset (linear, frictional).
      using Term = StaticBodyTerm<LinearSpringDashpot, true, FixedSpheres>;
      if (const auto* term = dynamic_cast<const Term*>(t.get())) return &term->geometry();
    }
  return nullptr;
}

double wrap(double v, double lo, double len) {
  double w = v - len * std::floor((v - lo) / len);
  if (w >= lo + len) w -= len;  // round-off at the top face
  return w;
}

void write_data(const std::string& path, const std::string& variant, double depth,
                const Simulation& sim) {
  const Grains& g = sim.grains();
  const ChannelSpec& c = *sim.scene().channel;
  const FixedSpheres* coat = coating_of(sim);
  if (!c.inserts.empty() && !coat)
    throw std::runtime_error("insert coating not found in " + variant);
  const std::size_t nfixed = coat ? coat->centres().size() : 0;
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw std::runtime_error("cannot write " + path);
  std::fprintf(f, "granflow peer state: preset=%s depth=%.17g time=%.17g\n\n", variant.c_str(),
               depth, sim.time());
  std::fprintf(f, "%zu atoms\n3 atom types\n\n", g.size() + nfixed);
  std::fprintf(f, "0 %.17g xlo xhi\n0 %.17g ylo yhi\n0 %.17g zlo zhi\n\n", c.width, c.height,
               c.depth);
  std::fprintf(f, "Atoms # sphere\n\n");
  // Grains in id order, so that the file does not depend on the cell sort.
  std::vector<std::size_t> order(g.size());
  for (std::size_t i = 0; i < g.size(); ++i) order[g.id[i]] = i;
  long id = 1;
  for (std::size_t i : order)
    std::fprintf(
        f, "%ld %d %.17g %.17g %.17g %.17g %.17g 0 0 0\n", id++, g.species[i] + 1,
        2.0 * g.radius[i],
        g.mass[i] / (std::numbers::pi / 6.0 * 8.0 * g.radius[i] * g.radius[i] * g.radius[i]),
        g.x[i], wrap(g.y[i], 0.0, c.height), wrap(g.z[i], 0.0, c.depth));
  if (coat)
    for (const Vec3& p : coat->centres())
      std::fprintf(f, "%ld %d %.17g 1 %.17g %.17g %.17g 0 0 0\n", id++, kCoatingType,
                   2.0 * coat->radius(), p.x(), p.y(), wrap(p.z(), 0.0, c.depth));
  std::fprintf(f, "\nVelocities\n\n");
  id = 1;
  for (std::size_t i : order)
    std::fprintf(f, "%ld %.17g %.17g %.17g %.17g %.17g %.17g\n", id++, g.vx[i], g.vy[i], g.vz[i],
                 g.wx[i], g.wy[i], g.wz[i]);
  for (std::size_t k = 0; k < nfixed; ++k) std::fprintf(f, "%ld 0 0 0 0 0 0\n", id++);
  std::fclose(f);
}

int prepare(const std::map<std::string, std::string>& opt) {
  const std::string out = opt.at("--out");
  std::filesystem::create_directories(out);  // before an hour of settling, not after
  const double depth = std::atof(opt.at("--depth").c_str());
  const double settle_ke = std::atof(opt.at("--settle-ke").c_str());
  const double flow = std::atof(opt.at("--flow").c_str());
  const double window = std::atof(opt.at("--window").c_str());
  const long continue_steps = std::atol(opt.at("--continue-steps").c_str());
  omp_set_num_threads(std::atoi(opt.at("--threads").c_str()));

  // One settled bed for every variant (settle the no-insert preset: the
  // variants differ only in their inserts, placed after settling).
  auto bed = std::make_unique<Simulation>(preset("no-insert", depth, settle_ke, 0.1));
  if (opt.count("--bed")) {
    // A bed settled before (DIR/bed.data of an earlier prepare at this depth).
    const Data data = read_data(opt.at("--bed"));
    if (data.depth != depth)
      throw std::runtime_error(opt.at("--bed") + ": depth differs from --depth");
    load_grains(data, bed->grains());
    bed->rebuild_neighbors();
    std::printf("settled bed read from %s: %zu grains\n", opt.at("--bed").c_str(),
                bed->grains().size());
  } else {
    ChannelProtocol protocol(*bed);
    const auto t0 = std::chrono::steady_clock::now();
    const SettleReport rep = protocol.settle([](const Simulation& s, double ke) {
      std::printf("  settling: t = %.0f, kinetic energy per grain %.3g\n", s.time(), ke);
      std::fflush(stdout);
    });
    std::printf("settled: %zu grains in %.1f time units (%.0f s), bed height %.2f\n", rep.grains,
                rep.time,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                rep.bed_height);
    write_data(out + "/bed.data", "no-insert", depth, *bed);
    std::printf("wrote %s/bed.data (reuse it with --bed)\n", out.c_str());
  }

  for (const std::string& variant : split(opt.at("--variants"), ',')) {
    Simulation sim(preset(variant, depth, settle_ke, 0.1));
    copy_grains(bed->grains(), sim.grains());
    sim.rebuild_neighbors();
    ChannelProtocol protocol(sim);
    const std::size_t removed = protocol.place_inserts();
    protocol.open();
    const auto per_window = static_cast<std::int64_t>(std::llround(window / sim.dt()));
    const int windows = static_cast<int>(std::llround(flow / window));
    std::vector<long> counts;
    long before = 0;
    std::printf("%s: %zu grains (%zu removed for the inserts), flowing %g time units\n",
                variant.c_str(), sim.grains().size(), removed, flow);
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < windows; ++k) {
      sim.advance(per_window);
      sim.rebuild_neighbors();  // wraps grains below the plate: the counter is exact
      counts.push_back(protocol.discharged() - before);
      before = protocol.discharged();
      std::printf("  t = %5.1f: %ld grains through the slot in the last %g\n", sim.time(),
                  counts.back(), window);
      std::fflush(stdout);
    }
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // Steadiness: mean and spread of the window counts in each half.
    auto stats = [&](std::size_t a, std::size_t b, double& mean, double& sd) {
      mean = 0.0, sd = 0.0;
      for (std::size_t k = a; k < b; ++k) mean += counts[k];
      mean /= static_cast<double>(b - a);
      for (std::size_t k = a; k < b; ++k) sd += (counts[k] - mean) * (counts[k] - mean);
      sd = b - a > 1 ? std::sqrt(sd / static_cast<double>(b - a - 1)) : 0.0;
    };
    const std::size_t half = counts.size() / 2;
    double m1, s1, m2, s2;
    stats(0, half, m1, s1);
    stats(half, counts.size(), m2, s2);
    std::printf(
        "%s: discharge per window of %g: first half %.1f +- %.1f (sd), second half %.1f +- %.1f; "
        "rate %.1f grains per time unit in the second half (%.0f s of flow)\n",
        variant.c_str(), window, m1, s1, m2, s2, m2 / window, secs);

    const std::string data_path = out + "/" + variant + ".data";
    write_data(data_path, variant, depth, sim);
    const FixedSpheres* coat = coating_of(sim);
    long large = 0, small = 0;
    for (std::size_t i = 0; i < sim.grains().size(); ++i)
      (sim.grains().species[i] == 0 ? large : small)++;
    std::ofstream meta(out + "/" + variant + ".meta");
    meta << "preset = " << variant << "\ndepth = " << depth << "\ngrains = " << sim.grains().size()
         << "\nlarge = " << large << "\nsmall = " << small
         << "\nfixed = " << (coat ? coat->centres().size() : 0) << "\nflow_time = " << sim.time()
         << "\nwindow = " << window << "\nwindow_counts =";
    for (long c : counts) meta << ' ' << c;
    meta << "\nsecond_half_mean = " << m2 << "\nsecond_half_sd = " << s2
         << "\nfirst_half_mean = " << m1 << "\nfirst_half_sd = " << s1 << "\n";
    std::printf("wrote %s\n", data_path.c_str());

    if (continue_steps > 0) {
      const long at = protocol.discharged();
      sim.advance(continue_steps);
      sim.rebuild_neighbors();
      std::printf("CONTINUED preset=%s steps=%ld discharged=%ld\n", variant.c_str(), continue_steps,
                  protocol.discharged() - at);
      meta << "continued_steps = " << continue_steps
           << "\ncontinued_discharged = " << protocol.discharged() - at << "\n";
    }
  }
  return 0;
}

int run(const std::map<std::string, std::string>& opt) {
  const Data data = read_data(opt.at("--data"));
  const long steps = std::atol(opt.at("--steps").c_str());
  const int threads = std::atoi(opt.at("--threads").c_str());
  const double skin = std::atof(opt.at("--skin").c_str());
  omp_set_num_threads(threads);

  Simulation sim(restart_scene(data, skin));
  Grains& g = sim.grains();
  const std::vector<std::int64_t> ids = restart(data, sim);
  const std::size_t ncoating = coating_count(data);
  // The grains through the slot from here: the wraps across the bottom face.
  const long wraps0 = sim.neighbor_search().wrap_counts()[1][0];

  const PhaseTimes before = sim.phase_times();
  std::vector<ContactTerm::ThreadTimes> times_before;
  for (const auto& term : sim.terms())
    if (!term->thread_times().empty()) times_before = term->thread_times();
  const auto t0 = std::chrono::steady_clock::now();
  sim.advance(steps);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const PhaseTimes& after = sim.phase_times();
  std::size_t listed = 0;
  for (const auto& t : sim.terms()) listed += t->list_size();
  const std::size_t touching = sim.contact_stats().contacts;
  sim.rebuild_neighbors();  // wraps the grains below the plate, outside the timing
  std::printf(
      "RESULT grains=%zu fixed=%zu steps=%ld seconds=%.6f discharged=%ld rebuilds=%ld threads=%d "
      "skin=%g"
      " neighbor=%.6f force=%.6f integrate=%.6f listed=%zu touching=%zu\n",
      g.size(), ncoating, steps, secs, sim.neighbor_search().wrap_counts()[1][0] - wraps0,
      sim.neighbor_rebuilds(), threads, skin, after.neighbor - before.neighbor,
      after.force - before.force, after.integrate - before.integrate, listed, touching);
  // Where each thread's pair-loop time went (ContactTerm::ThreadTimes), over
  // the timed steps: one line per thread.
  for (const auto& term : sim.terms()) {
    const std::vector<ContactTerm::ThreadTimes> now = term->thread_times();
    for (std::size_t t = 0; t < now.size(); ++t) {
      ContactTerm::ThreadTimes d = now[t];
      if (t < times_before.size()) {
        const ContactTerm::ThreadTimes& b = times_before[t];
        d.by_grain -= b.by_grain, d.pairs -= b.pairs, d.wait -= b.wait;
        d.reactions -= b.reactions, d.onto -= b.onto, d.kick -= b.kick;
      }
      std::printf(
          "THREAD %zu by_grain=%.6f pairs=%.6f wait=%.6f reactions=%.6f onto=%.6f "
          "kick=%.6f\n",
          t, d.by_grain, d.pairs, d.wait, d.reactions, d.onto, d.kick);
    }
  }
  if (opt.count("--dump")) {
    // The final state, one line per grain in the data file's order (atom id
    // k is line k): "id x y z vx vy vz wx wy wz", y in [0, H).
    std::FILE* f = std::fopen(opt.at("--dump").c_str(), "w");
    if (!f) throw std::runtime_error("cannot write " + opt.at("--dump"));
    for (std::size_t k = 0; k < ids.size(); ++k) {
      const std::size_t i = g.index_of_id[ids[k]];
      std::fprintf(f, "%zu %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", k + 1, g.x[i],
                   g.y[i], g.z[i], g.vx[i], g.vy[i], g.vz[i], g.wx[i], g.wy[i], g.wz[i]);
    }
    std::fclose(f);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || (std::strcmp(argv[1], "prepare") && std::strcmp(argv[1], "run"))) {
    std::fprintf(
        stderr,
        "usage: bench_peer_state prepare --out DIR [options] | run --data FILE [options]\n");
    return 2;
  }
  std::map<std::string, std::string> opt = {
      {"--depth", "5"},          {"--variants", "no-insert,two-inserts-L15"},
      {"--settle-ke", "1e-2"},   {"--flow", "10"},
      {"--window", "0.5"},       {"--threads", std::strcmp(argv[1], "run") ? "2" : "1"},
      {"--continue-steps", "0"}, {"--steps", "5000"},
      {"--skin", "0.1"}};
  for (int a = 2; a < argc; a += 2) {
    if (a + 1 >= argc ||
        (!opt.count(argv[a]) && std::strcmp(argv[a], "--out") && std::strcmp(argv[a], "--data") &&
         std::strcmp(argv[a], "--bed") && std::strcmp(argv[a], "--dump"))) {
      std::fprintf(stderr, "bench_peer_state: unknown option or missing value: %s\n", argv[a]);
      return 2;
    }
    opt[argv[a]] = argv[a + 1];
  }
  try {
    if (!std::strcmp(argv[1], "prepare")) {
      if (!opt.count("--out")) throw std::runtime_error("prepare needs --out DIR");
      return prepare(opt);
    }
    if (!opt.count("--data")) throw std::runtime_error("run needs --data FILE");
    return run(opt);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_peer_state: %s\n", e.what());
    return 1;
  }
}
