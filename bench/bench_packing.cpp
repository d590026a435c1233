// Particle-steps per second for a dense random packing of 20,000 bidisperse
// grains (diameters 1 and 0.5, number ratio 1:1, density 1) between two walls
// and on a floor under gravity, periodic in depth, with Silbert et al. (2001)
// contact parameters and dt = 1e-4. The packing is poured and settled first;
// the figures are taken on the settled bed (a dense, static contact network,
// the costliest state per grain), with 1 and 2 threads, as the median of
// several repeats. Prints peak memory (max resident set) at the end, and the
// cost of one run-time health check (granflow/health.hpp) against a step's.
//
//   bench_packing [--grains N] [--steps S] [--repeats R] [--settle T]
//                 [--health-interval K]   (steps between health checks; default
//                                          the scene's, 100; 0: none)
//                 [--law linear|hertz]    (hertz: Hertz-Mindlin, E = 1e5, e = 0.7,
//                                          mu = 0.5, for the cost of a law against
//                                          another)
#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "granflow/simulation.hpp"

using namespace granflow;

namespace {

Scene packing_scene(long grains, long health_interval, bool hertz) {
  Scene s;
  s.name = "bench-packing";
  // Width 40, depth 10; the pour region is tall enough for random placement.
  const double w = 40.0, depth = 10.0;
  const double volume = grains / 2.0 * (std::numbers::pi / 6.0) * (1.0 + 0.125);
  const double height = volume / (0.25 * w * depth);  // placed at solids fraction 0.25
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(w, height + 2.0, depth);
  s.box.periodic = {false, false, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},
             {"right", Vec3(w, 0, 0), Vec3(-1, 0, 0)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  RandomFill f;
  f.lo = Vec3(0, 0, 0);
  f.hi = Vec3(w, height, depth);
  f.counts = {{"large", static_cast<std::uint64_t>(grains / 2)},
              {"small", static_cast<std::uint64_t>(grains - grains / 2)}};
  f.seed = 2001;
  s.fills = {f};
  s.run.time_step = 1e-4;
  s.run.health.check_interval = health_interval;
  if (hertz) s.contacts.default_law = HertzMindlin{1e5, 0.3, 0.7, 0.5};
  return s;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  long grains = 20000, steps = 2000, repeats = 3, health_interval = HealthSpec{}.check_interval;
  double settle = 15.0;
  bool hertz = false;
  for (int a = 1; a + 1 < argc; a += 2) {
    if (!std::strcmp(argv[a], "--grains")) grains = std::atol(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--steps")) steps = std::atol(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--repeats")) repeats = std::atol(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--settle")) settle = std::atof(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--health-interval")) health_interval = std::atol(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--law") && (!std::strcmp(argv[a + 1], "hertz") ||
                                               !std::strcmp(argv[a + 1], "linear")))
      hertz = !std::strcmp(argv[a + 1], "hertz");
    else { std::fprintf(stderr, "unknown option %s\n", argv[a]); return 2; }
  }

  Simulation sim(packing_scene(grains, health_interval, hertz));
  omp_set_num_threads(std::min(2, omp_get_num_procs()));
  const auto settle_steps = static_cast<std::int64_t>(settle / sim.dt());
  std::printf(
      "bench_packing: %zu grains, law %s (%s pair loop), settling %g time units (%lld steps)\n",
      sim.grains().size(), hertz ? "hertz_mindlin" : "linear",
      (hertz ? HertzMindlin::kVectorised : LinearSpringDashpot::kVectorised) ? "vectorised" : "row",
      settle, static_cast<long long>(settle_steps));
  sim.advance(settle_steps);
  const Energies e = sim.energies();
  std::printf("settled: kinetic energy per grain %.3g, contacts %zu\n",
              e.kinetic() / sim.grains().size(), sim.contact_stats().contacts);

  std::printf("health check every %ld steps%s\n", health_interval, health_interval ? "" : " (off)");
  std::printf("%8s %14s %14s %14s %10s\n", "threads", "median p-s/s", "min", "max", "rebuilds");
  double base = 0.0;
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    std::vector<double> rates;
    long rebuilds = 0;
    for (long r = 0; r < repeats; ++r) {
      const long before = sim.neighbor_rebuilds();
      const auto t0 = std::chrono::steady_clock::now();
      sim.advance(steps);
      const double secs =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      rates.push_back(static_cast<double>(sim.grains().size()) * steps / secs);
      rebuilds += sim.neighbor_rebuilds() - before;
    }
    const double med = median(rates);
    if (threads == 1) base = med;
    std::printf("%8d %14.4g %14.4g %14.4g %10ld   speed-up %.2f\n", threads, med,
                *std::min_element(rates.begin(), rates.end()),
                *std::max_element(rates.begin(), rates.end()), rebuilds, med / base);
  }
  // One health check against one step, each the median of 21 (2 threads:
  // the check runs on one, the step on both).
  {
    std::vector<double> check, step;
    for (int r = 0; r < 21; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      sim.check_health();
      check.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      t0 = std::chrono::steady_clock::now();
      sim.step();
      step.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    const double c = median(check), st = median(step);
    std::printf("health check: %.3g ms, a step %.3g ms (2 threads): %.3g steps' worth; every %ld "
                "steps (the default) %.2f%% of the run time\n",
                1e3 * c, 1e3 * st, c / st, HealthSpec{}.check_interval,
                100.0 * c / (st * static_cast<double>(HealthSpec{}.check_interval)));
  }
  const PhaseTimes& t = sim.phase_times();
  std::printf("phase seconds (whole run): neighbor %.2f force %.2f integrate %.2f\n", t.neighbor,
              t.force, t.integrate);
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  std::printf("peak memory (max RSS): %.1f MiB\n", ru.ru_maxrss / 1024.0);
  return 0;
}
