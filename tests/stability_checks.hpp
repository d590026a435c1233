// What the stability and health tests share: closed forms of the linear
// spring-dashpot contact (the stability time scale, the integrator's limit),
// the potential energy the periodic wraps add, and the checks every
// stability case makes (watch(), expect_guard_protects()).
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "granflow/simulation.hpp"
#include "scene_builders.hpp"

namespace granflow::testing {

// The stability time scale of a linear contact: t_s = (pi / omega0) /
// (sqrt(1 + zeta^2) + zeta), omega0^2 = k / m_eff, zeta = gamma_n / (2 omega0).
inline double time_scale(double k, double gamma_n, double m_eff) {
  const double w = std::sqrt(k / m_eff), zeta = 0.5 * gamma_n / w;
  return std::numbers::pi / w / (std::sqrt(1.0 + zeta * zeta) + zeta);
}
// The integrator's limit: dt < (2 / pi) t_s, i.e. omega0 dt < 2 (sqrt(1 + zeta^2) - zeta).
inline double stable_limit(double k, double gamma_n, double m_eff) {
  return 2.0 / std::numbers::pi * time_scale(k, gamma_n, m_eff);
}

inline LinearSpringDashpot linear(double k_n, double gamma_n, double mu) {
  LinearSpringDashpot l;
  l.k_n = k_n, l.gamma_n = gamma_n, l.mu = mu;
  return l;
}

// The potential energy the periodic wraps have added since `ref` (masses per
// axis and side, as the neighbour search counts them).
inline double wrap_work(const Simulation& sim, const std::array<std::array<double, 2>, 3>& ref) {
  const auto& m = sim.neighbor_search().wrap_masses();
  const Vec3 len = sim.box().length(), g = sim.scene().gravity;
  double w = 0.0;
  for (int a = 0; a < 3; ++a)
    if (sim.box().periodic[a])
      w += -g[a] * len[a] * ((m[a][0] - ref[a][0]) - (m[a][1] - ref[a][1]));
  return w;
}

// ---- what every case asserts -------------------------------------------------

struct Watch {
  double max_overlap = 0.01;  // largest overlap / smaller diameter allowed
  long every = 10;            // steps between samples
  // Where every grain must stay (walls); true everywhere by default.
  std::function<bool(const Grains&, std::size_t)> inside = [](const Grains&, std::size_t) {
    return true;
  };
  // Called at every sample, after the checks (a case's own measurements).
  std::function<void(const Simulation&)> observe;
};

struct Record {
  double max_overlap = 0.0;                                    // largest overlap ratio seen
  double max_gain = -std::numeric_limits<double>::infinity();  // max of E - E(0) - W
  double wrap_work = 0.0;                                      // W at the end
  long samples = 0;
};

// Runs `steps` steps (the health check on, at its defaults) and checks the
// four properties every w.every steps. Returns what it saw.
inline Record watch(Simulation& sim, long steps, const Watch& w) {
  Record rec;
  const std::size_t n = sim.grains().size();
  const double e0 = sim.energies().total();
  const auto wraps0 = sim.neighbor_search().wrap_masses();
  for (long s = 1; s <= steps; ++s) {
    sim.step();
    if (s % w.every != 0 && s != steps) continue;
    ++rec.samples;
    const Grains& g = sim.grains();
    EXPECT_EQ(g.size(), n) << "grains lost at step " << sim.step_index();
    if (g.size() != n) return rec;
    std::vector<std::int64_t> ids(g.id);
    std::sort(ids.begin(), ids.end());
    for (std::size_t k = 0; k < n; ++k)
      if (ids[k] != static_cast<std::int64_t>(k)) {
        ADD_FAILURE() << "grain ids are not 0.." << n - 1 << " at step " << sim.step_index();
        return rec;
      }
    for (std::size_t i = 0; i < n; ++i) {
      const bool finite = std::isfinite(g.x[i]) && std::isfinite(g.y[i]) && std::isfinite(g.z[i]) &&
                          std::isfinite(g.vx[i]) && std::isfinite(g.vy[i]) &&
                          std::isfinite(g.vz[i]) && std::isfinite(g.wx[i]) &&
                          std::isfinite(g.wy[i]) && std::isfinite(g.wz[i]);
      if (!finite) {
        ADD_FAILURE() << "grain " << g.id[i] << " not finite at step " << sim.step_index();
        return rec;
      }
      if (!w.inside(g, i)) {
        ADD_FAILURE() << "grain " << g.id[i] << " escaped to " << g.position(i).transpose()
                      << " at step " << sim.step_index();
        return rec;
      }
    }
    const Energies e = sim.energies();
    const ContactStats c = sim.contact_stats();
    rec.wrap_work = wrap_work(sim, wraps0);
    const double gain = e.total() - e0 - rec.wrap_work;
    rec.max_gain = std::max(rec.max_gain, gain);
    rec.max_overlap = std::max(rec.max_overlap, c.max_overlap_ratio);
    const double slack = 0.1 * (e.kinetic() + e.elastic) +
                         1e-9 * (std::abs(e0) + std::abs(e.potential) + e.kinetic());
    if (gain > slack) {
      ADD_FAILURE() << "energy grew by " << gain << " without input (slack " << slack
                    << ") at step " << sim.step_index();
      return rec;
    }
    if (c.max_overlap_ratio > w.max_overlap) {
      ADD_FAILURE() << "overlap " << c.max_overlap_ratio << " of grains " << c.worst_a << ", "
                    << c.worst_b << " above " << w.max_overlap << " at step " << sim.step_index();
      return rec;
    }
    if (w.observe) w.observe(sim);
  }
  return rec;
}

// The guard's limit is the closed form, it refuses a step just above it
// naming the pair, and a step 2% above `unstable_limit` (the integrator's
// limit for a pair the case holds in lasting contact), admitted with
// time_step_fraction 1, goes bad within `steps` and the health check stops it.
// (An empty `pair` takes the one the report names: where every pair has the
// same time scale, as with restitution and contact time given, any may be
// the shortest by a rounding.) With steps = 0 only the refusal is checked.
inline void expect_guard_protects(Scene s, double t_s, std::string pair, double unstable_limit,
                                  long steps) {
  s.run.time_step = 0.1 * t_s * 0.999;
  {
    Simulation sim(s);
    const TimeStepReport& r = sim.time_step_report();
    const PairTiming& p = r.pairs[r.shortest];
    if (pair.empty()) pair = p.a + "-" + p.b;
    EXPECT_EQ(p.a + "-" + p.b, pair);
    EXPECT_NEAR(r.dt_max() / (0.1 * t_s), 1.0, 1e-12);
    EXPECT_NEAR(r.stable_dt_max() / (2.0 / std::numbers::pi * t_s), 1.0, 1e-12);
  }
  s.run.time_step = 0.1 * t_s * 1.001;
  try {
    Simulation sim(s);
    ADD_FAILURE() << "the guard admitted " << s.run.time_step << " above its limit " << 0.1 * t_s;
  } catch (const SceneError& e) {
    EXPECT_EQ(e.field(), "run.time_step");
    EXPECT_NE(std::string(e.what()).find(pair + " contacts"), std::string::npos) << e.what();
  }
  if (steps == 0) return;
  s.run.time_step = 1.02 * unstable_limit;
  EXPECT_LE(s.run.time_step, t_s) << "the forced step must be one the guard can be told to admit";
  s.run.time_step_fraction = 1.0;
  Simulation sim(s);
  try {
    sim.advance(steps);
    ADD_FAILURE() << "a run at 1.02 x the stability limit " << unstable_limit
                  << " did not go bad in " << steps << " steps";
  } catch (const HealthError& e) {
    const HealthDiagnostic& d = e.diagnostic();
    EXPECT_EQ(d.step % s.run.health.check_interval, 0);
    EXPECT_FALSE(d.grains.empty());
    EXPECT_NE(std::string(e.what()).find("at step " + std::to_string(d.step)), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("stability limit"), std::string::npos) << e.what();
  }
}

// Grains on a jittered lattice in [lo, hi], spacing a, at rest.
inline std::vector<ExplicitGrain> lattice(const Vec3& lo, const Vec3& hi, double a, double d,
                                          unsigned seed, double jitter) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-jitter, jitter);
  std::vector<ExplicitGrain> out;
  for (double y = lo.y(); y <= hi.y() + 1e-9; y += a)
    for (double z = lo.z(); z <= hi.z() + 1e-9; z += a)
      for (double x = lo.x(); x <= hi.x() + 1e-9; x += a)
        out.push_back(grain(Vec3(x + u(rng), y, z + u(rng)), Vec3::Zero(), d));
  return out;
}

}  // namespace granflow::testing
