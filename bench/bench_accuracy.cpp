// Error against run time (issue 7): what accuracy a run buys with its wall time.
//
// Part 1, the reduced channel (preset no-insert at a small depth, the fill seed
// 1 for every run): a ladder of settings, each run's wall time and its error,
// against the most refined run of its group, in four flow quantities measured
// with the engine's own code:
//   discharge rate   grains through the slot per unit time and unit depth
//                    (ChannelProtocol::discharged); relative error;
//   exit n_l - n_s   the mean over the window of the exit region's
//                    composition (measure::region_composition over
//                    measure::default_exit_region); absolute error (it is a
//                    difference of fractions, near 0 early in the flow);
//   solids fraction  the bulk solids fraction (slab_solids_fraction between
//                    5 d_p above the plate and 5 d_p below bed_height(), as
//                    the engine's output observable), mean over the window;
//                    relative error;
//   u_y profile      the window's time-averaged binned u_y (FieldSampler,
//                    FieldAverager, the paper's 2 x 2 bins) averaged over
//                    the rows y in [--profile-y], per column: u_y(x);
//                    relative L2 error ||u - u_ref|| / ||u_ref||.
// Groups (each shares the settled bed of its depth; see "Settled beds"):
//   dt      dt = f t_s for f in --fractions (t_s the guard's stability time
//           scale of the stiffest pair, small-small); k_n 2e5, depth --depth,
//           skin 0.1; reference: the smallest f;
//   k_n     k_n in --stiffness at f = 0.1 (so dt scales as k_n^-1/2), gamma_n
//           scaled as k_n^1/2 so that every pair keeps its damping ratio and
//           restitution; reference: the stiffest. Its error is how far a
//           softer grain is from the stiffest, at the same cost per contact
//           duration: the soft-particle error, not a time-step error;
//   depth   B in --depths at f = 0.1, k_n 2e5; the quantities are per unit
//           depth (or intensive), reference: the deepest. Its error is the
//           finite-depth error of a periodic slab;
//   skin    the Verlet skin in --skins at f = 0.1; reference: skin 0.1. The
//           skin changes which pairs the list holds beyond the contact
//           range, not the physics: its differences are round-off grown by
//           the chaos of the flow, the same as the floor's;
//   floor   the f = 0.1 run again with one grain moved by 1e-9 d_p when the
//           slot opens: the statistical floor. A dense granular flow is
//           chaotic; two runs that differ in the last bits decorrelate within
//           a few time units, so a time-averaged quantity over a window has a
//           run-to-run scatter that no setting removes. Errors at the floor
//           say nothing about the setting. The floor printed is the RMS of
//           the chaos-only differences (the perturbed run and the skin runs,
//           each against the f = 0.1 run).
//
// Settled beds: one fill per depth, settled once (k_n 2e5, dt = --settle-fraction
// t_s; settling only has to make a bed, and every run of a depth starts from
// the same one) and kept in memory through the checkpoint mechanism
// (Simulation::save_state, ChannelProtocol::save_state). A run of another
// step restores it with the SIM section's time step (the f64 at byte 24, see
// the layout in engine/src/simulation_state.cpp) rewritten to its own, and
// another k_n with the forces recomputed (refresh_forces, done for every run
// so that all are treated alike): the bed's overlaps are ~1e-3 d_p at k_n
// 2e4, so a bed settled at 2e5 is a settled bed at every k_n of the ladder.
// Then the slot opens, --warmup of flow is discarded, and --window is measured.
//
// Part 2, a single collision (collision_probe.hpp): the relative error of the
// restitution and of the contact duration against the closed form as dt / t_c
// shrinks, RMS over 16 positions of the contact's start within a step and 8
// steps around each nominal dt (collision_probe.hpp says why), and
// the observed order (least-squares log-log slope over dt / t_c <= 0.1).
//
// Part 3 (--fit): the collision's error models, error = a1 f + a2 f^2, f = dt / t_s, as
// the table engine/src/accuracy.cpp holds them. The flow's models come from the
// CSV: scripts/accuracy.py (the same form, fitted over the dt group's errors
// above twice the floor).
//
//   bench_accuracy [--depth 2.5] [--depths 2.5,3] [--fractions 0.025,0.05,0.1,0.2]
//                  [--stiffness 2e4,2e5,2e6] [--skins 0.05,0.1,0.2]
//                  [--warmup 0.5] [--window 2] [--sample-interval 0.1]
//                  [--settle-ke 1e-2] [--settle-fraction 0.3] [--threads 2]
//                  [--profile-y 10,30] [--groups dt,k_n,depth,skin,floor]
//                  [--csv accuracy.csv] [--no-channel] [--no-collision] [--fit]
//
// Wall times are of the flow only (warmup and window, sampling included), on
// --threads threads; the load average is printed with them.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "collision_probe.hpp"
#include "granflow/accuracy.hpp"
#include "granflow/channel.hpp"
#include "granflow/measure/bed.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"

using namespace granflow;

namespace {

struct Options {
  double depth = 2.5;
  std::vector<double> depths{2.5, 3};
  std::vector<double> fractions{0.025, 0.05, 0.1, 0.2};
  std::vector<double> stiffness{2e4, 2e5, 2e6};
  std::vector<double> skins{0.05, 0.1, 0.2};
  double warmup = 0.5, window = 2.0, sample_interval = 0.1;
  double settle_ke = 1e-2, settle_fraction = 0.3;
  int threads = 2;
  double profile_y0 = 10.0, profile_y1 = 30.0;
  std::set<std::string> groups{"dt", "k_n", "depth", "skin", "floor"};
  std::string csv = "accuracy.csv";
  bool channel = true, collision = true, fit = false;
};

constexpr double kBaseKn = 2e5, kBaseFraction = 0.1, kBaseSkin = 0.1, kPerturbation = 1e-9;

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

// ---------------------------------------------------------------------------
// Scenes and settled beds

// The reduced channel at depth B and stiffness k_n (damping ratio kept), its
// step f t_s, skin `skin`.
Scene channel_scene(const Options& o, double depth, double k_n, double fraction, double skin) {
  PresetOptions p;
  p.depth = depth;
  p.seed = 1;
  v1::Scene proto = preset_scene("no-insert", p);
  proto.mutable_channel()->set_settle_kinetic_energy(o.settle_ke);
  Scene s = scene_from_proto(proto);
  auto& law = std::get<LinearSpringDashpot>(s.contacts.default_law);
  law.gamma_n = law.gamma_n.value() * std::sqrt(k_n / law.k_n);  // zeta = gamma_n / (2 omega0) kept
  law.k_n = k_n;
  law.k_t = 2.0 / 7.0 * k_n;
  s.run.skin = skin;
  s.run.time_step_fraction = std::min(1.0, std::max(kBaseFraction, fraction * (1.0 + 1e-9)));
  s.run.health.check_interval = 100;
  const TimeStepReport r = guard_time_scales(s);
  s.run.time_step = fraction * r.pairs[r.shortest].t_limit;
  return s;
}

struct Bed {
  std::string sim, channel;  // the SIM and CHAN sections
  double dt = 0.0;
  SettleReport report;
  double wall = 0.0;
};

Bed settle_bed(const Options& o, double depth) {
  Scene s = channel_scene(o, depth, kBaseKn, o.settle_fraction, kBaseSkin);
  const auto t0 = std::chrono::steady_clock::now();
  Simulation sim(s);
  ChannelProtocol protocol(sim);
  Bed bed;
  bed.report = protocol.settle();
  bed.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  StateWriter a, b;
  sim.save_state(a);
  protocol.save_state(b);
  bed.sim = a.take(), bed.channel = b.take();
  bed.dt = sim.dt();
  std::printf("settled B = %g: %zu grains, t = %.2f, bed %.2f d_p, %.0f s wall (dt %.4g)\n", depth,
              sim.grains().size(), bed.report.time, bed.report.bed_height, bed.wall, bed.dt);
  std::fflush(stdout);
  return bed;
}

// The SIM section's time step is the f64 after three u64 counts (byte 24).
constexpr std::size_t kDtOffset = 24;

void restore_bed(const Bed& bed, Simulation& sim, ChannelProtocol& protocol) {
  std::string state = bed.sim;
  double old_dt;
  std::memcpy(&old_dt, state.data() + kDtOffset, sizeof old_dt);
  if (old_dt != bed.dt)
    throw std::runtime_error("the SIM section's layout changed: no dt at byte 24");
  const double dt = sim.dt();
  std::memcpy(state.data() + kDtOffset, &dt, sizeof dt);
  StateReader in(state, "settled bed, SIM");
  sim.restore_state(in);
  StateReader ch(bed.channel, "settled bed, CHAN");
  protocol.restore_state(ch);
}

// ---------------------------------------------------------------------------
// One run of the ladder

struct Setting {
  double fraction = kBaseFraction, k_n = kBaseKn, depth = 3.0, skin = kBaseSkin;
  bool perturbed = false;
  auto key() const { return std::make_tuple(fraction, k_n, depth, skin, perturbed); }
};

struct Run {
  Setting s;
  double dt = 0.0, t_s = 0.0;
  std::size_t grains = 0;
  double wall = 0.0, particle_steps = 0.0;
  double discharge = 0.0;   // per unit time and depth
  double exit = 0.0;        // mean n_l - n_s in the exit region
  double phi = 0.0;         // mean bulk solids fraction
  std::vector<double> uy;   // u_y(x), the window's mean over the profile rows
  long rebuilds = 0;
};

Run run_flow(const Options& o, const Bed& bed, const Setting& st) {
  Scene scene = channel_scene(o, st.depth, st.k_n, st.fraction, st.skin);
  Simulation sim(scene);
  ChannelProtocol protocol(sim);
  restore_bed(bed, sim, protocol);
  if (st.perturbed) {
    const std::size_t i = sim.grains().index_of_id[0];
    sim.grains().x[i] += kPerturbation;
  }
  sim.refresh_forces();
  protocol.open();

  Run r;
  r.s = st;
  r.dt = sim.dt();
  r.t_s = sim.time_step_report().pairs[sim.time_step_report().shortest].t_limit;
  r.grains = sim.grains().size();
  const measure::SpeciesClasses classes = measure::SpeciesClasses::by_diameter(sim.scene().species);
  const measure::Region exit = measure::default_exit_region(*sim.scene().channel);
  measure::FieldSampler sampler(measure::make_bin_grid(sim.box()), classes, st.depth);
  measure::FieldAverager averager(sampler.grid());

  const auto warm_steps = static_cast<std::int64_t>(std::llround(o.warmup / r.dt));
  const auto sample_steps = std::max<std::int64_t>(1, std::llround(o.sample_interval / r.dt));
  const auto samples = std::max<std::int64_t>(1, std::llround(o.window / (sample_steps * r.dt)));
  const long rebuilds0 = sim.neighbor_rebuilds();
  const auto t0 = std::chrono::steady_clock::now();
  sim.advance(warm_steps);
  const long d0 = protocol.discharged();
  const double time0 = sim.time();
  double exit_sum = 0.0, phi_sum = 0.0;
  long exit_n = 0;
  for (std::int64_t k = 0; k < samples; ++k) {
    sim.advance(sample_steps);
    averager.add(sampler.sample(sim.grains(), sim.time()));
    const measure::RegionComposition c = measure::region_composition(sim.grains(), classes, exit);
    if (std::isfinite(c.difference)) exit_sum += c.difference, ++exit_n;
    const double h = bed_height(sim);
    phi_sum += h > 12.0 ? slab_solids_fraction(sim, 5.0, h - 5.0) : 0.0;
  }
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double steps = static_cast<double>(warm_steps + samples * sample_steps);
  r.particle_steps = steps * static_cast<double>(r.grains);
  r.rebuilds = sim.neighbor_rebuilds() - rebuilds0;
  r.discharge = static_cast<double>(protocol.discharged() - d0) / (sim.time() - time0) / st.depth;
  r.exit = exit_n ? exit_sum / static_cast<double>(exit_n) : std::nan("");
  r.phi = phi_sum / static_cast<double>(samples);
  const measure::FieldAverage avg = averager.average();
  const measure::BinGrid& g = avg.grid;
  const auto uy = avg[measure::Field::uy];
  for (int i = 0; i < g.nx; ++i) {
    double sum = 0.0;
    int n = 0;
    for (int j = 0; j < g.ny; ++j) {
      const double yc = g.y_centre(j), v = uy[g.index(i, j)];
      if (yc >= o.profile_y0 && yc <= o.profile_y1 && std::isfinite(v)) sum += v, ++n;
    }
    r.uy.push_back(n ? sum / n : std::nan(""));
  }
  return r;
}

struct Error {
  double discharge = 0, exit = 0, phi = 0, uy = 0;
};

Error error_of(const Run& r, const Run& ref) {
  Error e;
  e.discharge = std::abs(r.discharge - ref.discharge) / std::abs(ref.discharge);
  e.exit = std::abs(r.exit - ref.exit);
  e.phi = std::abs(r.phi - ref.phi) / ref.phi;
  double num = 0.0, den = 0.0;
  for (std::size_t i = 0; i < r.uy.size() && i < ref.uy.size(); ++i)
    if (std::isfinite(r.uy[i]) && std::isfinite(ref.uy[i]))
      num += (r.uy[i] - ref.uy[i]) * (r.uy[i] - ref.uy[i]), den += ref.uy[i] * ref.uy[i];
  e.uy = den > 0.0 ? std::sqrt(num / den) : std::nan("");
  return e;
}

std::string label_of(const std::string& group, const Setting& s) {
  char b[64];
  if (group == "dt") std::snprintf(b, sizeof b, "dt = %.3g t_s", s.fraction);
  else if (group == "k_n") std::snprintf(b, sizeof b, "k_n = %.0e", s.k_n);
  else if (group == "depth") std::snprintf(b, sizeof b, "B = %g", s.depth);
  else if (group == "skin") std::snprintf(b, sizeof b, "skin = %.3g", s.skin);
  else std::snprintf(b, sizeof b, s.perturbed ? "perturbed 1e-9" : "unperturbed");
  return b;
}

struct Row {
  std::string group, label;
  const Run* run;
  const Run* ref;
  Error err;
};

// ---------------------------------------------------------------------------

std::vector<double> parse_list(const char* s) {
  std::vector<double> v;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ',')) v.push_back(std::atof(item.c_str()));
  return v;
}

struct CollisionFit {
  collision::TwoTermFit e, t_c;  // in dt / t_s
  double f_min = 0.0, f_max = 0.0;
};

// Orders: the log-log slope over the smallest steps (dt / t_c in [0.001, 0.01],
// the asymptotic order) and over [0.02, 0.1] (the range DEM runs use).
CollisionFit collision_section() {
  const std::vector<double> ratios{0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001};
  collision::Probe paper;
  std::printf(
      "\n== single collision: two small grains head-on, k_n = %.0e, gamma_n = %g (zeta = %.4f), "
      "v0 = %g; closed form e = %.5f, t_c = %.5g; relative errors, RMS (max) over %d starts "
      "within a step x %d steps spreading t_c / dt over one\n",
      paper.k_n, paper.gamma_n, collision::zeta(paper), paper.v0, collision::restitution(paper),
      collision::duration(paper), paper.phases, paper.spreads);
  const double t_c = collision::duration(paper);
  const double t_s = stability_time_scale(collision::omega0(paper), collision::zeta(paper));
  std::printf("%10s %10s %12s %12s %12s %12s\n", "dt/t_c", "dt/t_s", "e RMS", "e max",
              "t_c RMS", "t_c max");
  std::vector<double> fs, es, ts;
  for (double ratio : ratios) {
    const collision::Errors e = collision::errors(paper, ratio);
    std::printf("%10.4g %10.4g %12.4e %12.4e %12.4e %12.4e\n", ratio, ratio * t_c / t_s,
                e.restitution_rms, e.restitution_max, e.duration_rms, e.duration_max);
    fs.push_back(ratio * t_c / t_s), es.push_back(e.restitution_rms), ts.push_back(e.duration_rms);
  }
  CollisionFit out;
  out.e = collision::fit_two_term(fs, es, 2.0);
  out.t_c = collision::fit_two_term(fs, ts, 2.0);
  out.f_min = fs.back(), out.f_max = fs.front();
  std::printf("fit in f = dt/t_s: e error = %.4g f + %.4g f^2; t_c error = %.4g f + %.4g f^2\n",
              out.e.a1, out.e.a2, out.t_c.a1, out.t_c.a2);

  std::printf("\nobserved orders (log-log slopes of the RMS errors) against the damping ratio:\n");
  std::printf("%8s %10s %22s %22s\n", "zeta", "e", "restitution: fine/DEM", "duration: fine/DEM");
  for (double zeta : {0.0, collision::zeta(paper), 0.1, 0.3}) {
    collision::Probe p = paper;
    p.gamma_n = 2.0 * zeta * collision::omega0(p);
    std::vector<double> xf, ef, tf, xd, ed, td;
    for (double ratio : ratios) {
      const collision::Errors e = collision::errors(p, ratio);
      if (ratio <= 0.01)
        xf.push_back(ratio), ef.push_back(e.restitution_rms), tf.push_back(e.duration_rms);
      if (ratio >= 0.02 && ratio <= 0.1)
        xd.push_back(ratio), ed.push_back(e.restitution_rms), td.push_back(e.duration_rms);
    }
    std::printf("%8.4f %10.5f %10.3f / %-10.3f %10.3f / %-10.3f\n", zeta, collision::restitution(p),
                collision::log_log_slope(xf, ef), collision::log_log_slope(xd, ed),
                collision::log_log_slope(xf, tf), collision::log_log_slope(xd, td));
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int a = 1; a < argc; ++a) {
    const char* f = argv[a];
    const bool has = a + 1 < argc;
    auto next = [&] { return argv[++a]; };
    if (!std::strcmp(f, "--no-channel")) o.channel = false;
    else if (!std::strcmp(f, "--no-collision")) o.collision = false;
    else if (!std::strcmp(f, "--fit")) o.fit = true;
    else if (!has) { std::fprintf(stderr, "%s needs a value\n", f); return 2; }
    else if (!std::strcmp(f, "--depth")) o.depth = std::atof(next());
    else if (!std::strcmp(f, "--depths")) o.depths = parse_list(next());
    else if (!std::strcmp(f, "--fractions")) o.fractions = parse_list(next());
    else if (!std::strcmp(f, "--stiffness")) o.stiffness = parse_list(next());
    else if (!std::strcmp(f, "--skins")) o.skins = parse_list(next());
    else if (!std::strcmp(f, "--warmup")) o.warmup = std::atof(next());
    else if (!std::strcmp(f, "--window")) o.window = std::atof(next());
    else if (!std::strcmp(f, "--sample-interval")) o.sample_interval = std::atof(next());
    else if (!std::strcmp(f, "--settle-ke")) o.settle_ke = std::atof(next());
    else if (!std::strcmp(f, "--settle-fraction")) o.settle_fraction = std::atof(next());
    else if (!std::strcmp(f, "--threads")) o.threads = std::atoi(next());
    else if (!std::strcmp(f, "--csv")) o.csv = next();
    else if (!std::strcmp(f, "--profile-y")) {
      const auto v = parse_list(next());
      if (v.size() != 2) { std::fprintf(stderr, "--profile-y: give y0,y1\n"); return 2; }
      o.profile_y0 = v[0], o.profile_y1 = v[1];
    } else if (!std::strcmp(f, "--groups")) {
      o.groups.clear();
      std::stringstream in(next());
      std::string g;
      while (std::getline(in, g, ',')) o.groups.insert(g);
    } else { std::fprintf(stderr, "unknown option %s\n", f); return 2; }
  }
  omp_set_num_threads(o.threads);
  std::printf("bench_accuracy: %d threads; load average at start %s\n", o.threads,
              load_average().c_str());

  CollisionFit cfit{};
  if (o.collision) cfit = collision_section();

  std::vector<Row> rows;
  std::map<std::string, Error> floor_rms;
  double floors[4] = {0, 0, 0, 0};
  std::map<std::tuple<double, double, double, double, bool>, Run> runs;
  if (o.channel) {
    // The settings of each group; the f = 0.1, k_n 2e5, skin 0.1 run at --depth is in all.
    const Setting base{kBaseFraction, kBaseKn, o.depth, kBaseSkin, false};
    std::vector<std::pair<std::string, std::vector<Setting>>> groups;
    auto with = [&](auto change) {
      Setting s = base;
      change(s);
      return s;
    };
    // A group varies one field of the base over its values.
    auto axis = [&](const char* name, const std::vector<double>& values, double Setting::*field) {
      if (!o.groups.count(name)) return;
      std::vector<Setting> v;
      for (double x : values) v.push_back(with([&](Setting& s) { s.*field = x; }));
      groups.emplace_back(name, v);
    };
    axis("dt", o.fractions, &Setting::fraction);
    axis("k_n", o.stiffness, &Setting::k_n);
    axis("depth", o.depths, &Setting::depth);
    axis("skin", o.skins, &Setting::skin);
    if (o.groups.count("floor"))
      groups.emplace_back("floor",
                          std::vector<Setting>{base, with([](Setting& s) { s.perturbed = true; })});

    std::printf("\n== reduced channel (no-insert), fill seed 1; flow: %.3g warmup + %.3g measured, "
                "samples every %.3g; u_y profile rows y in [%g, %g]\n",
                o.warmup, o.window, o.sample_interval, o.profile_y0, o.profile_y1);
    std::map<double, Bed> beds;
    for (const auto& [name, settings] : groups)
      for (const Setting& s : settings) {
        if (runs.count(s.key())) continue;
        if (!beds.count(s.depth)) beds.emplace(s.depth, settle_bed(o, s.depth));
        Run r = run_flow(o, beds.at(s.depth), s);
        std::printf("  run %-8s %-18s dt %.4g: %.1f s wall, %.3g particle-steps, Q/B %.3f, "
                    "exit %.4f, phi %.4f, %ld rebuilds (load %s)\n",
                    name.c_str(), label_of(name, s).c_str(), r.dt, r.wall, r.particle_steps,
                    r.discharge, r.exit, r.phi, r.rebuilds, load_average().c_str());
        std::fflush(stdout);
        runs.emplace(s.key(), std::move(r));
      }

    // References and errors.
    for (const auto& [name, settings] : groups) {
      const Setting* ref = &settings.front();
      for (const Setting& s : settings) {
        if (name == "dt" && s.fraction < ref->fraction) ref = &s;
        if (name == "k_n" && s.k_n > ref->k_n) ref = &s;
        if (name == "depth" && s.depth > ref->depth) ref = &s;
        if ((name == "skin" || name == "floor") && s.key() == base.key()) ref = &s;
      }
      const Run& rr = runs.at(ref->key());
      for (const Setting& s : settings) {
        const Run& r = runs.at(s.key());
        rows.push_back({name, label_of(name, s), &r, &rr, error_of(r, rr)});
      }
    }
    // The floor: RMS of the chaos-only differences (perturbed and skin runs against the base).
    int n = 0;
    for (const Row& row : rows)
      if ((row.group == "floor" || row.group == "skin") && row.run != row.ref) {
        floors[0] += row.err.discharge * row.err.discharge,
            floors[1] += row.err.exit * row.err.exit;
        floors[2] += row.err.phi * row.err.phi, floors[3] += row.err.uy * row.err.uy;
        ++n;
      }
    for (double& f : floors) f = n ? std::sqrt(f / n) : std::nan("");

    std::printf("\n%-6s %-18s %9s %9s %10s %10s %9s %9s %9s %9s\n", "group", "setting", "dt",
                "wall s", "p-steps", "Q/B", "err Q", "err exit", "err phi", "err u_y");
    for (const Row& row : rows)
      std::printf("%-6s %-18s %9.3g %9.1f %10.3g %10.4f %9.3g %9.3g %9.3g %9.3g%s\n",
                  row.group.c_str(), row.label.c_str(), row.run->dt, row.run->wall,
                  row.run->particle_steps, row.run->discharge, row.err.discharge, row.err.exit,
                  row.err.phi, row.err.uy, row.run == row.ref ? "  (reference)" : "");
    std::printf("%-6s %-18s %9s %9s %10s %10s %9.3g %9.3g %9.3g %9.3g  (RMS of %d chaos-only "
                "differences: perturbed, skins)\n",
                "floor", "statistical floor", "", "", "", "", floors[0], floors[1], floors[2],
                floors[3], n);
    std::printf("load average at end %s\n", load_average().c_str());

    std::ofstream csv(o.csv);
    csv << "group,setting,fraction,k_n,depth,skin,perturbed,dt,t_s,grains,wall_s,particle_steps,"
           "rebuilds,discharge_rate,exit_difference,solids_fraction,err_discharge_rate,"
           "err_exit_difference,err_solids_fraction,err_uy_profile,reference\n";
    csv.precision(8);
    for (const Row& row : rows) {
      const Run& r = *row.run;
      csv << row.group << ",\"" << row.label << "\"," << r.s.fraction << "," << r.s.k_n << ","
          << r.s.depth << "," << r.s.skin << "," << r.s.perturbed << "," << r.dt << "," << r.t_s
          << "," << r.grains << "," << r.wall << "," << r.particle_steps << "," << r.rebuilds
          << "," << r.discharge << "," << r.exit << "," << r.phi << "," << row.err.discharge
          << "," << row.err.exit << "," << row.err.phi << "," << row.err.uy << ","
          << (row.run == row.ref ? 1 : 0) << "\n";
    }
    csv << "floor,\"statistical floor\",,,,,,,,,,,,,,," << floors[0] << "," << floors[1] << ","
        << floors[2] << "," << floors[3] << ",0\n";
    std::printf("wrote %s\n", o.csv.c_str());
  }

  if (o.fit) {
    std::printf(
        "\n== error models, error = max(floor, a1 f + a2 f^q), f = dt/t_s "
        "(engine/src/accuracy.cpp)\n");
    if (o.collision)
      std::printf("    restitution:      a1 %.4g, a2 %.4g, q 2, f in [%.4g, %.4g], floor 0\n"
                  "    contact_duration: a1 %.4g, a2 %.4g, q 2, f in [%.4g, %.4g], floor 0\n",
                  cfit.e.a1, cfit.e.a2, cfit.f_min, cfit.f_max, cfit.t_c.a1, cfit.t_c.a2,
                  cfit.f_min, cfit.f_max);
  }
  return 0;
}
