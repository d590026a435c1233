// The stability map of the step loop: for one linear spring-dashpot contact
// (stability_probe.hpp: a grain resting on a floor wall, m_eff = m), the
// largest stable time step against the damping ratio zeta, found by bisection
// with the engine itself, beside the theory: undamped, velocity Verlet is
// stable for omega0 dt < 2, dt / t_c0 < 2 / pi; with the damping force taken
// at the half-kicked velocity, for omega0 dt < 2 (sqrt(1 + zeta^2) - zeta)
// (contact/law.hpp). t_c0 = pi / omega0 is the undamped contact duration,
// t_c = t_c0 / sqrt(1 - zeta^2) the damped one (infinite from zeta = 1 on), e
// the restitution coefficient exp(-zeta pi / sqrt(1 - zeta^2)). The last
// column is the guard's default step, 0.1 t_s, as a fraction of the measured
// limit (it is 0.1 pi / 2 = 0.157 wherever the theory holds).
//
//   bench_stability_map [--steps S] [--iterations K]
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <numbers>

#include "stability_probe.hpp"

using namespace granflow;

int main(int argc, char** argv) {
  stability::Probe probe;
  int iterations = 24;
  for (int a = 1; a + 1 < argc; a += 2) {
    if (!std::strcmp(argv[a], "--steps")) probe.steps = std::atol(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--iterations")) iterations = std::atoi(argv[a + 1]);
    else { std::fprintf(stderr, "unknown option %s\n", argv[a]); return 2; }
  }
  std::printf("bench_stability_map: grain on a floor, k_n = %g, m = pi/6, t_c0 = %.4g; "
              "%ld steps per probe, %d bisections\n",
              probe.k_n, stability::undamped_duration(probe), probe.steps, iterations);
  std::printf("undamped theory: dt / t_c0 < 2 / pi = %.5f\n\n", 2.0 / std::numbers::pi);
  std::printf("%6s %8s %10s %12s %12s %9s %10s %12s\n", "zeta", "e", "t_c/t_c0",
              "measured", "theory", "meas/th", "dt/t_c", "guard/meas");
  const double zetas[] = {0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7,
                          0.9, 1.0,  1.5,  2.0, 3.0, 5.0, 10.0};
  for (const double zeta : zetas) {
    probe.zeta = zeta;
    const stability::Limit m = stability::largest_stable_ratio(probe, iterations);
    const double theory = stability::theory_ratio(zeta);
    const bool rebounds = zeta < 1.0;
    const double tc = rebounds ? 1.0 / std::sqrt(1.0 - zeta * zeta) : INFINITY;
    const double e =
        rebounds ? std::exp(-zeta * std::numbers::pi / std::sqrt(1.0 - zeta * zeta)) : 0.0;
    const double guard = 0.1 / (std::sqrt(1.0 + zeta * zeta) + zeta);  // 0.1 t_s / t_c0
    char per_tc[16] = "         -";  // no rebound: no finite contact duration
    if (rebounds) std::snprintf(per_tc, sizeof per_tc, "%10.4f", m.ratio / tc);
    std::printf("%6.2f %8.4f %10.4f %12.5f %12.5f %9.4f %s %12.4f%s\n", zeta, e, tc, m.ratio,
                theory, m.ratio / theory, per_tc, guard / m.ratio,
                m.ceiling_stable ? "  (the guard's ceiling was stable)" : "");
    std::fflush(stdout);
  }
  return 0;
}
