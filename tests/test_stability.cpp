// Stability on stiff and extreme cases (issue 7, part 2), the stability map's
// closed form (part 3), and the run-time health check (part 4).
//
// Every case runs at the guard's own step (dt_max = time_step_fraction 0.1 x
// the stability time scale t_s of the stiffest pair) and asserts, at every
// sample of watch():
// - no NaN or infinity in any position, velocity or angular velocity;
// - no energy growth without input: E(t) <= E(0) + W(t) + 0.1 M(t) + 1e-9 |E|
//   with E = kinetic + elastic + potential, M = kinetic + elastic, and W the
//   potential energy the periodic wrap added (a grain carried by +L along
//   gravity gains m |g| L). The slack: velocity Verlet conserves a shadow
//   energy H with E - H = (dt^2 / 8) |M^(-1/2) K x|^2 <= (omega dt)^2 / 4 x El
//   while a linear contact lasts, and a contact that opens or closes within a
//   step errs by the same order in the energy it hands back (an undamped
//   collision at the guard's step returns 1.002 of its energy); damping and
//   friction only take energy out. At the guard's step omega0 dt <= 0.1 pi
//   for a binary contact, (omega0 dt)^2 / 4 = 0.025: 0.1 M leaves a factor 4
//   for a packing's faster modes and errors of several collisions adding up.
//   An instability grows without bound instead, past any such slack;
// - the largest overlap below the fraction of the smaller diameter each case
//   states, with the estimate it comes from;
// - no grain lost: the count and the ids 0..n-1 are kept, every grain stays
//   where the case's walls keep it;
// and the guard: its limit is the closed form 0.1 t_s of the stiffest pair,
// t_s = (pi / omega0) / (sqrt(1 + zeta^2) + zeta), it refuses a step just
// above it naming run.time_step and the pair, and a step 2% above the
// integrator's stability limit (2 / pi) t_s of a pair the case holds in
// lasting contact, forced past the guard (time_step_fraction 1), makes the run
// go bad, which the health check stops with a HealthError (so the refused
// step really is one the integrator cannot take).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "granflow/channel.hpp"
#include "granflow/channel_geometry.hpp"
#include "scene_builders.hpp"
#include "stability_probe.hpp"

namespace granflow {
namespace {

using testing::at;
using testing::grain;
using testing::sphere_mass;

constexpr double kPi = std::numbers::pi;

// ---- closed forms ----------------------------------------------------------

// The stability time scale of a linear contact: t_s = (pi / omega0) /
// (sqrt(1 + zeta^2) + zeta), omega0^2 = k / m_eff, zeta = gamma_n / (2 omega0).
double time_scale(double k, double gamma_n, double m_eff) {
  const double w = std::sqrt(k / m_eff), zeta = 0.5 * gamma_n / w;
  return kPi / w / (std::sqrt(1.0 + zeta * zeta) + zeta);
}
// The integrator's limit: dt < (2 / pi) t_s, i.e. omega0 dt < 2 (sqrt(1 + zeta^2) - zeta).
double stable_limit(double k, double gamma_n, double m_eff) {
  return 2.0 / kPi * time_scale(k, gamma_n, m_eff);
}

LinearSpringDashpot linear(double k_n, double gamma_n, double mu) {
  LinearSpringDashpot l;
  l.k_n = k_n, l.gamma_n = gamma_n, l.mu = mu;
  return l;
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
  double max_overlap = 0.0;  // largest overlap ratio seen
  double max_gain = -std::numeric_limits<double>::infinity();  // max of E - E(0) - W
  double wrap_work = 0.0;    // W at the end
  long samples = 0;
};

// The potential energy the periodic wraps have added since `ref` (masses per
// axis and side, as the neighbour search counts them).
double wrap_work(const Simulation& sim, const std::array<std::array<double, 2>, 3>& ref) {
  const auto& m = sim.neighbor_search().wrap_masses();
  const Vec3 len = sim.box().length(), g = sim.scene().gravity;
  double w = 0.0;
  for (int a = 0; a < 3; ++a)
    if (sim.box().periodic[a])
      w += -g[a] * len[a] * ((m[a][0] - ref[a][0]) - (m[a][1] - ref[a][1]));
  return w;
}

// Runs `steps` steps (the health check on, at its defaults) and checks the
// four properties every w.every steps. Returns what it saw.
Record watch(Simulation& sim, long steps, const Watch& w) {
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
void expect_guard_protects(Scene s, double t_s, std::string pair, double unstable_limit,
                           long steps) {
  s.run.time_step = 0.1 * t_s * 0.999;
  {
    Simulation sim(s);
    const TimeStepReport& r = sim.time_step_report();
    const PairTiming& p = r.pairs[r.shortest];
    if (pair.empty()) pair = p.a + "-" + p.b;
    EXPECT_EQ(p.a + "-" + p.b, pair);
    EXPECT_NEAR(r.dt_max() / (0.1 * t_s), 1.0, 1e-12);
    EXPECT_NEAR(r.stable_dt_max() / (2.0 / kPi * t_s), 1.0, 1e-12);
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
std::vector<ExplicitGrain> lattice(const Vec3& lo, const Vec3& hi, double a, double d,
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

// ---- k_n = 1e8 -------------------------------------------------------------

// A pile of 36 grains (d = 1) falling about 4 d_p onto a floor, periodic in x
// and z, with k_n = 1e8 (500 times Silbert's) at the guard's step: omega0 =
// 1.95e4 for a pair, dt = 1.6e-5. Impacts at v <= sqrt(2 g 5) = 3.2 press a
// pair by at most v sqrt(m_eff / k_n) = 1.6e-4 d_p and a grain on the floor by
// 2.3e-4: the bound 1% leaves a factor 40 for grains hit from above.
Scene stiff_pile(double k_n) {
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(4, 8, 4);
  s.box.periodic = {true, false, true};
  s.species = {{"grain", 1.0, 1.0}};
  s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k_n, 50.0, 0.5);
  s.grains = lattice(Vec3(0.6, 0.6, 0.6), Vec3(3.4, 4.6, 3.4), 4.0 / 3.0, 1.0, 1, 0.1);
  return s;
}

TEST(Stability, StiffContactsAtTheGuardsStep) {
  Scene s = stiff_pile(1e8);
  const double m_eff = sphere_mass(1.0) / 2.0;
  const double t_s = time_scale(1e8, 50.0, m_eff);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  ASSERT_NEAR(sim.dt() / 1.6e-5, 1.0, 0.01);
  Watch w;
  w.max_overlap = 0.01;
  w.every = 50;
  w.inside = [](const Grains& g, std::size_t i) { return g.y[i] > 0.0; };
  const Record r = watch(sim, static_cast<long>(2.5 / sim.dt()), w);
  EXPECT_GT(r.max_overlap, 1e-5) << "the grains should have landed";
  expect_guard_protects(s, t_s, "grain-grain", stable_limit(1e8, 50.0, m_eff), 200000);
}

// ---- restitution near 0 and near 1, damping past critical -------------------

struct ImpactResult {
  std::vector<double> t, overlap;  // per step while in contact or after
  double restitution = 0.0;
  double max_overlap = 0.0;
  double dt = 0.0;
};

// A grain (d = 1) hits a floor at v0 along -y, no gravity, at the guard's
// step (dt_max, set by the scene's stiffest pair); steps until it has left
// (or `steps` pass), sampling the overlap every step.
ImpactResult wall_impact(const LinearSpringDashpot& law, double v0, long steps,
                         double* wall_t_s = nullptr, double dt_scale = 1.0) {
  Scene s = testing::empty_scene();
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = law;
  s.grains = {grain(Vec3(0, -4.5, 0), Vec3(0, -v0, 0))};  // touching at t = 0
  s.run.time_step = 1e-7;
  const TimeStepReport probe = Simulation(s).time_step_report();
  if (wall_t_s) *wall_t_s = probe.pairs.back().t_limit;  // grain-wall, the last pair listed
  s.run.time_step = dt_scale * probe.dt_max();
  Simulation sim(s);
  ImpactResult out;
  out.dt = sim.dt();
  bool left = false;
  for (long k = 0; k < steps && !left; ++k) {
    sim.step();
    const double overlap = 0.5 - (sim.grains().y[0] + 5.0);
    out.t.push_back(sim.time());
    out.overlap.push_back(overlap);
    out.max_overlap = std::max(out.max_overlap, overlap);
    left = overlap < 0.0;
  }
  out.restitution = sim.grains().vy[0] / v0;
  return out;
}

// Restitution e and contact time t_c given (each pair gets k = m_eff (omega^2
// + beta^2), gamma_n = 2 beta, beta = -ln(e) / t_c, omega = pi / t_c): e =
// 0.01 is zeta = 0.826 (t_s = 0.471 pi / omega0), e = 0.99 is zeta = 0.0032.
// At the guard's step the grain leaves with the closed-form e up to the error
// of the step in which the contact opens and closes, where the damping force
// jumps by m gamma_n v: at most gamma_n dt (v0 + e v0) in the speed, and
// (omega0 dt)^2 / 4 from the shadow energy: |e_meas - e| <= gamma_n dt (1 + e)
// + (omega0 dt)^2 / 4 (0.28 for e = 0.01: a step of t_s / 10 resolves a
// contact that strongly damped only to that; 0.026 for e = 0.99). The peak
// overlap is (v0 / omega) e^(-beta t*) sin(omega t*), t* = atan(omega / beta)
// / omega, sampled every step: within 1 - cos(omega0 dt) of it, plus the
// integrator's O(dt) error of the damping, bounded the same way.
TEST(Stability, RestitutionNearZeroAndNearOne) {
  for (const double e : {0.01, 0.99}) {
    SCOPED_TRACE("e = " + std::to_string(e));
    const double t_c = 0.01, v0 = 2.0, m = sphere_mass(1.0);
    LinearSpringDashpot law;
    law.restitution = e, law.contact_time = t_c, law.mu = 0.0;
    const double omega = kPi / t_c, beta = -std::log(e) / t_c;
    const double omega0 = std::hypot(omega, beta), gamma_n = 2.0 * beta;
    double t_s = 0.0;
    const ImpactResult r = wall_impact(law, v0, 100000, &t_s);
    EXPECT_NEAR(t_s / time_scale(m * omega0 * omega0, gamma_n, m), 1.0, 1e-12);
    const double dt = r.dt;
    EXPECT_NEAR(dt / (0.1 * t_s), 1.0, 1e-12) << "e and t_c given: every pair has the same t_s";
    const double bound = gamma_n * dt * (1.0 + e) + std::pow(omega0 * dt, 2) / 4.0;
    EXPECT_NEAR(r.restitution, e, bound);
    EXPECT_LE(r.restitution, 1.0 + std::pow(omega0 * dt, 2) / 4.0) << "energy grew in the impact";
    const double ts = std::atan(omega / beta) / omega;
    const double peak = v0 / omega * std::exp(-beta * ts) * std::sin(omega * ts);
    EXPECT_NEAR(r.max_overlap / peak, 1.0, 1.0 - std::cos(omega0 * dt) + bound);
    EXPECT_LT(r.max_overlap, 0.01) << "v0 / omega0 = " << v0 / omega0;
    EXPECT_GT(r.overlap.back(), -0.5) << "left the wall by more than a step";
    // The guard with this law: two grains stacked on a floor under gravity
    // (lasting contacts), forced 2% above the integrator's limit (2 / pi)
    // t_s: the same for every pair, since each gets e and t_c.
    Scene stack = testing::empty_scene();
    stack.gravity = Vec3(0, -1, 0);
    stack.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
    stack.contacts.default_law = law;
    stack.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero()), grain(Vec3(0, -3.5, 0), Vec3::Zero())};
    expect_guard_protects(stack, t_s, "", 2.0 / kPi * t_s, 20000);
  }
}

// Past critical damping (zeta = 2, 10; k_n and gamma_n given): the contact
// never ends by itself. In the overdamped oscillator delta'' + 2 zeta omega0
// delta' + omega0^2 delta = 0 with delta(0) = 0, delta'(0) = v0, delta(t) = v0
// (e^{s1 t} - e^{s2 t}) / (s1 - s2), s1,2 = omega0 (-zeta +- sqrt(zeta^2 -
// 1)): the grain sinks in, then creeps back, its overlap decaying to zero. The
// guard's step is 0.1 t_s of the scene's stiffest pair (grain-grain, m / 2),
// t_s = (pi / omega0) / (sqrt(1 + zeta^2) + zeta): the old guard, which
// measured steps against the undamped duration whatever the damping,
// admitted 0.1 pi / omega0, which at zeta = 10 is 3.1 times the integrator's
// limit. The step loop takes the damping force at the half-kicked velocity
// v(t - dt/2) = v - (dt/2) a: to first order the damped equation with the
// mass raised by m gamma_n dt / 2, a relative error of about gamma_n dt / 4
// = zeta omega0 dt / 2 in the trajectory (omega0 dt = 0.070 and 0.016 here,
// zeta omega0 dt = 0.14 and 0.16). The departure from the closed form must
// stay below zeta omega0 dt of the peak, and halve with the step (first
// order: within 0.4 to 0.6 at dt / 2).
TEST(Stability, DampingPastCriticalFollowsTheOverdampedClosedForm) {
  for (const double zeta : {2.0, 10.0}) {
    SCOPED_TRACE("zeta = " + std::to_string(zeta));
    const double k = 2e5, m = sphere_mass(1.0), v0 = 1.0;
    const double w = std::sqrt(k / m), gamma_n = 2.0 * zeta * w;
    const double root = std::sqrt(zeta * zeta - 1.0);
    const double s1 = w * (-zeta + root), s2 = w * (-zeta - root);
    auto closed = [&](double t) { return v0 * (std::exp(s1 * t) - std::exp(s2 * t)) / (s1 - s2); };
    double departure[2] = {0.0, 0.0}, dt[2] = {0.0, 0.0}, peak = 0.0;
    for (int half = 0; half < 2; ++half) {
      const ImpactResult r = wall_impact(linear(k, gamma_n, 0.0), v0, 20000 << half, nullptr,
                                         half ? 0.5 : 1.0);
      dt[half] = r.dt;
      for (std::size_t j = 0; j < r.t.size(); ++j) {
        peak = std::max(peak, closed(r.t[j]));
        departure[half] = std::max(departure[half], std::abs(r.overlap[j] - closed(r.t[j])));
      }
      EXPECT_EQ(r.t.size(), static_cast<std::size_t>(20000 << half)) << "the grain left the wall";
      EXPECT_LT(r.overlap.back(), 0.02 * peak) << "it creeps back towards zero overlap";
      EXPECT_GT(r.overlap.back(), 0.0);
    }
    EXPECT_NEAR(dt[0] / (0.1 * time_scale(k, gamma_n, m / 2.0)), 1.0, 1e-12);
    EXPECT_LT(departure[0] / peak, zeta * w * dt[0]);
    EXPECT_NEAR(departure[1] / departure[0], 0.5, 0.1) << "first order in dt";
    // The old guard's step, 0.1 pi / omega0: refused now, and unstable.
    Scene s = testing::empty_scene();
    s.gravity = Vec3(0, -1, 0);
    s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
    s.contacts.default_law = linear(k, gamma_n, 0.0);
    s.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero())};  // resting on the floor
    // The scene's stiffest pair is grain-grain (m_eff = m / 2); the floor
    // holds the grain, so the forced step is 2% above the floor's limit.
    expect_guard_protects(s, time_scale(k, gamma_n, m / 2.0), "grain-grain",
                          stable_limit(k, gamma_n, m), 20000);
    if (zeta == 10.0) {
      s.run.time_step = 0.1 * kPi / std::sqrt(k / (m / 2.0));  // the old guard's limit
      s.run.time_step_fraction = 0.1;
      EXPECT_THROW(Simulation{s}, SceneError);
      EXPECT_GT(s.run.time_step, 2.0 * stable_limit(k, gamma_n, m / 2.0));
    }
  }
}

// ---- size ratio 10 ----------------------------------------------------------

// A grain of d = 1 dropped 0.02 onto a floor covered with 144 grains of d =
// 0.1 (a 12 x 12 square layer) in a 1.2 x 1.2 box of walls, mass ratio 1000,
// Silbert's k_n = 2e5: the guard's stiffest pair is small-small (m_eff =
// 2.6e-4, dt = 1.1e-5). The large grain (v = 0.2) lands on about four small
// ones, each squeezed between it and the floor by springs in series: the
// overlap per contact is about v sqrt(m_L / (4 k_n / 2)) / 2 = 1.1e-4, 1.1e-3
// of the small diameter, and the large grain's weight alone presses each by
// m_L g / (4 k_n) = 6.5e-7: the bound 2% of d = 0.1 leaves a factor 18.
TEST(Stability, SizeRatioTen) {
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(1.2, 3, 1.2);
  s.species = {{"large", 1.0, 1.0}, {"small", 0.1, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},   {"right", Vec3(1.2, 0, 0), Vec3(-1, 0, 0)},
             {"back", Vec3(0, 0, 0), Vec3(0, 0, 1)},   {"front", Vec3(0, 0, 1.2), Vec3(0, 0, -1)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(2e5, 50.0, 0.5);
  for (int i = 0; i < 12; ++i)
    for (int k = 0; k < 12; ++k) {
      ExplicitGrain g = grain(Vec3(0.05 + 0.1 * i, 0.05, 0.05 + 0.1 * k), Vec3::Zero(), 0.1);
      g.species = "small";
      s.grains.push_back(g);
    }
  ExplicitGrain big = grain(Vec3(0.6, 0.1 + 0.5 + 0.02, 0.6), Vec3::Zero(), 1.0);
  big.species = "large";
  s.grains.push_back(big);
  const double m_small = sphere_mass(0.1);
  const double t_s = time_scale(2e5, 50.0, m_small / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  ASSERT_EQ(sim.time_step_report().pairs[sim.time_step_report().shortest].a, "small");
  Watch w;
  w.max_overlap = 0.02;
  w.every = 100;
  w.inside = [](const Grains& g, std::size_t i) {
    return g.x[i] > 0 && g.x[i] < 1.2 && g.z[i] > 0 && g.z[i] < 1.2 && g.y[i] > 0;
  };
  // The large grain lands on the small ones and bounces on them (their
  // damping, m_eff gamma_n v with m_eff ~ m_small, hardly slows a grain 1000
  // times heavier), never pushing through: it sits in the hollow between four
  // small grains (centres 0.05 from its axis in x and z), so its centre rests
  // at 0.05 + sqrt(0.55^2 - 2 x 0.05^2) = 0.59545 less the overlaps; it must
  // stay above that less two overlaps of the bound.
  double lowest = 1.0;
  w.observe = [&](const Simulation& m) { lowest = std::min(lowest, m.grains().y[at(m, 144)]); };
  watch(sim, static_cast<long>(0.4 / sim.dt()), w);
  const double nest = 0.05 + std::sqrt(0.55 * 0.55 - 2.0 * 0.05 * 0.05);
  EXPECT_LT(lowest, nest + 1e-3) << "it should have landed";
  EXPECT_GT(lowest, nest - 2.0 * 0.02 * 0.1);
  expect_guard_protects(s, t_s, "small-small", stable_limit(2e5, 50.0, m_small), 40000);
}

// ---- head-on impacts at high speed ------------------------------------------

// Two grains (d = 1) meet head-on at v_rel = 100 sqrt(g d_p), and a grain
// hits a wall at 50: Silbert's k_n = 2e5 and gamma_n = 50 at the guard's step.
// The damped oscillator gives the peak overlap (v / omega) e^(-beta t*)
// sin(omega t*) = 0.111 d_p for the pair and 0.080 for the wall, and e =
// exp(-beta pi / omega); the step errs by the bounds of RestitutionNearZero...
// (here gamma_n dt (1 + e) + (omega0 dt)^2 / 4 = 0.057), the sampled peak by at
// most 1 - cos(omega0 dt). The grains neither pass through each other nor
// stick: they part at the closed-form speed.
TEST(Stability, HeadOnImpactsAtHighSpeed) {
  const double k = 2e5, gamma_n = 50.0;
  for (const bool wall : {false, true}) {
    SCOPED_TRACE(wall ? "grain-wall at 50" : "grain-grain at 100");
    const double v0 = wall ? 50.0 : 100.0;
    const double m_eff = wall ? sphere_mass(1.0) : sphere_mass(1.0) / 2.0;
    Scene s = testing::empty_scene(20.0);
    s.contacts.default_law = linear(k, gamma_n, 0.5);
    if (wall) {
      s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
      s.grains = {grain(Vec3(0, -4.499, 0), Vec3(0, -v0, 0))};
    } else {
      s.grains = {grain(Vec3(-0.5005, 0, 0), Vec3(0.5 * v0, 0, 0)),
                  grain(Vec3(0.5005, 0, 0), Vec3(-0.5 * v0, 0, 0))};
    }
    // The guard's step for the scene's stiffest pair (grain-grain, m / 2).
    s.run.time_step = 0.1 * time_scale(k, gamma_n, sphere_mass(1.0) / 2.0);
    Simulation sim(s);
    auto overlap = [&](const Simulation& m) {
      return wall ? 0.5 - (m.grains().y[0] + 5.0)
                  : 1.0 - (m.grains().position(at(m, 1)) - m.grains().position(at(m, 0))).norm();
    };
    Watch w;
    w.max_overlap = 0.2;  // the health check's default bound; the peaks are 0.11 and 0.08
    w.every = 1;
    double peak = 0.0;
    bool touched = false;
    w.observe = [&](const Simulation& m) {
      peak = std::max(peak, overlap(m));
      touched = touched || overlap(m) > 0.0;
    };
    watch(sim, 200, w);
    EXPECT_LT(overlap(sim), 0.0) << "still in contact after 200 steps";
    ASSERT_TRUE(touched);
    const double w0 = std::sqrt(k / m_eff), beta = 0.5 * gamma_n,
                 omega = std::sqrt(w0 * w0 - beta * beta);
    const double ts = std::atan(omega / beta) / omega;
    const double expect_peak = v0 / omega * std::exp(-beta * ts) * std::sin(omega * ts);
    const double e = std::exp(-beta * kPi / omega);
    const double dt = sim.dt();
    const double bound = gamma_n * dt * (1.0 + e) + std::pow(w0 * dt, 2) / 4.0;
    EXPECT_NEAR(peak / expect_peak, 1.0, 1.0 - std::cos(w0 * dt) + bound);
    const double v_after = wall ? sim.grains().vy[0]
                                : sim.grains().vx[at(sim, 1)] - sim.grains().vx[at(sim, 0)];
    EXPECT_NEAR(v_after / v0, e, bound) << "closed-form e = " << e;
  }
  // The unstable step, 2% above the pair's limit, is refused; forced, a pair
  // at that speed goes straight through: the overlap check stops it.
  Scene s = testing::empty_scene(20.0);
  s.contacts.default_law = linear(k, gamma_n, 0.5);
  s.gravity = Vec3(0, -1, 0);
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero()), grain(Vec3(0, -3.5, 0), Vec3::Zero())};
  const double m = sphere_mass(1.0);
  expect_guard_protects(s, time_scale(k, gamma_n, m / 2.0), "grain-grain",
                        stable_limit(k, gamma_n, m / 2.0), 20000);
}

// ---- a dense packing under a large overburden ------------------------------

// Seven close-packed (111) layers of 12 grains (d = 1), ABC stacked, in a box
// periodic in x and z (3 x 2 sqrt(3)) on a floor: six of density 1 under a lid
// of density 500 (each lid grain 262, 83 times the six light grains under
// it), released from rest with every contact just touching. Static
// equilibrium in closed form: every grain of a layer carries the same load
// (the lattice's symmetry; the in-plane contacts stay unloaded), each sits on
// three below with the contact normals at cos(theta) = sqrt(2/3) from the
// vertical. The floor presses each bottom grain with the column's weight W0 =
// (6 m + M) g, an overlap W0 / k_n = 1.32e-3 d_p, the largest. Between layers
// L and L + 1 the upper grain sinks by W_{L+1} / (3 (k_n cos^2(theta) + k_t
// sin^2(theta))), W_{L+1} the weight above layer L per column: the sinking
// moves each contact along its normal (the spring k_n) and across it (the
// sticking tangential spring k_t = 2/7 k_n; f_t / f_n = (2/7) tan(theta) =
// 0.20 < mu = 0.5, so it sticks), a link of stiffness 16/7 k_n. So the lid
// sinks by W0 / k_n + sum_L W_{L+1} / (16/7 k_n) = 4.778e-3. Released at
// zero load, the floor overshoots to at most about twice the static overlap
// (a step load on a linear system; 1.78 measured): the bound 2.5 x 1.32e-3.
// gamma_n = 5000 overdamps the light contacts (zeta = 2.9 between light
// grains: the guard's step is a sixth of the undamped one's) and damps the
// lid's slow mode (omega ~ 14) within the run.
TEST(Stability, DensePackingUnderALargeOverburden) {
  const double k = 2e5, gamma_n = 5000.0, m = sphere_mass(1.0), heavy = 500.0;
  const double h = std::sqrt(2.0 / 3.0);  // layer spacing, d = 1
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(3, 10, 2.0 * std::sqrt(3.0));
  s.box.periodic = {true, false, true};
  s.species = {{"grain", 1.0, 1.0}};
  s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k, gamma_n, 0.5);
  const int layers = 7;
  for (int l = 0; l < layers; ++l) {
    // ABC: each layer shifted by (1/2, 1/(2 sqrt 3)) in (x, z).
    const double sx = 0.5 * (l % 3), sz = (l % 3) / (2.0 * std::sqrt(3.0));
    for (int row = 0; row < 4; ++row)
      for (int c = 0; c < 3; ++c) {
        const double x = std::fmod(c + 0.5 * (row % 2) + sx + 0.25, 3.0);
        const double z = std::fmod(row * std::sqrt(3.0) / 2.0 + sz + 0.1, 2.0 * std::sqrt(3.0));
        s.grains.push_back(
            grain(Vec3(x, 0.5 + l * h, z), Vec3::Zero(), 1.0, l == layers - 1 ? heavy : 1.0));
      }
  }
  const double t_s = time_scale(k, gamma_n, m / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  const double M = heavy * m, W0 = 6.0 * m + M;
  const double floor_overlap = W0 / k;
  Watch w;
  w.max_overlap = 2.5 * floor_overlap;
  w.every = 100;
  w.inside = [](const Grains& g, std::size_t i) { return g.y[i] > 0.0; };
  const Record r = watch(sim, static_cast<long>(8.0 / sim.dt()), w);
  EXPECT_GT(r.max_overlap, 1.5 * floor_overlap) << "the load should overshoot on the floor";
  // At rest in the static closed form.
  const Grains& g = sim.grains();
  EXPECT_LT(sim.energies().kinetic(), 1e-3 * sim.energies().elastic);
  double sink = W0 / k;
  for (int l = 0; l + 1 < layers; ++l) sink += ((layers - 2 - l) * m + M) / (16.0 / 7.0 * k);
  for (std::size_t i = 0; i < g.size(); ++i) {
    const int layer = static_cast<int>(g.id[i] / 12);
    if (layer == 0) {
      EXPECT_NEAR((0.5 - g.y[i]) / floor_overlap, 1.0, 0.01) << "grain " << g.id[i];
    }
    if (layer == layers - 1) {
      EXPECT_NEAR((0.5 + (layers - 1) * h - g.y[i]) / sink, 1.0, 0.01) << "lid grain " << g.id[i];
    }
  }
  expect_guard_protects(s, t_s, "grain-grain", stable_limit(k, gamma_n, m / 2.0), 20000);
}

// ---- grains exactly on a periodic face and on the slot's rim ---------------

// Zero gravity, periodic in x, y and z ([0, 4)^3), undamped: a grain exactly
// at the corner (0, 0, 0) and one given at the opposite corner (4, 4, 4) (on
// the hi faces: wrapped to (0, 0, 0) + ... when the world is assembled) less
// 1.001 / sqrt(3) along the diagonal, approaching along it: they meet across
// all three faces at once. Closed form: the relative velocity reverses (e = 1
// to within the shadow-energy error (omega0 dt)^2 / 4 of the guard's step),
// momentum is kept exactly up to round-off, and both grains stay in the box.
TEST(Stability, GrainsExactlyOnPeriodicFaces) {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(4, 4, 4);
  s.box.periodic = {true, true, true};
  s.contacts.default_law = linear(2e5, 0.0, 0.0);
  const Vec3 u = Vec3(1, 1, 1).normalized();
  const double v0 = 1.0;
  s.grains = {grain(Vec3(0, 0, 0), -0.5 * v0 * u), grain(Vec3(4, 4, 4) - 1.001 * u, 0.5 * v0 * u),
              grain(Vec3(2, 4, 2), Vec3::Zero()), grain(Vec3(4, 2, 0), Vec3::Zero())};
  const double m = sphere_mass(1.0);
  const double t_s = time_scale(2e5, 0.0, m / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  for (std::size_t i = 0; i < 4; ++i)
    for (int a = 0; a < 3; ++a) {
      EXPECT_GE(sim.grains().position(i)[a], 0.0);
      EXPECT_LT(sim.grains().position(i)[a], 4.0) << "grain " << sim.grains().id[i];
    }
  Watch w;
  w.max_overlap = 0.01;  // v0 sqrt(m_eff / k) = 1.1e-3
  w.every = 1;
  w.inside = [](const Grains& g, std::size_t i) {
    // Positions are wrapped at rebuilds: between them a grain strays by less than the skin.
    for (int a = 0; a < 3; ++a)
      if (g.position(i)[a] < -0.1 || g.position(i)[a] >= 4.1) return false;
    return true;
  };
  const Record r = watch(sim, 400, w);
  EXPECT_GT(r.max_overlap, 1e-4) << "they should have met across the faces";
  const Vec3 v_rel = sim.grains().velocity(at(sim, 1)) - sim.grains().velocity(at(sim, 0));
  const double dt = sim.dt(), w0 = std::sqrt(2e5 / (m / 2.0));
  EXPECT_NEAR(v_rel.dot(u) / v0, -1.0, std::pow(w0 * dt, 2) / 4.0);
  Vec3 p = Vec3::Zero();
  for (std::size_t i = 0; i < 4; ++i) p += m * sim.grains().velocity(i);
  EXPECT_LT(p.norm(), 1e-12);
  // The guard refuses a step above its limit. (No forced run here: a single
  // impact at a step past the limit is resolved badly, not unboundedly; the
  // other cases force runs with lasting contacts.)
  expect_guard_protects(s, t_s, "grain-grain", 0.0, 0);
}

// A small channel (2W = 8, slot 2: the rims at x = 3 and 5), the slot open,
// grains resting on the plate under gravity at its equilibrium overlap: one
// exactly over each rim (the face and the edge meet under it: the normal is
// +y either way, it stays), one on the periodic depth's face z = 0, one 1e-3
// inside the slot at each rim (the edge pushes it in, it tips and falls
// through, re-enters at the top through the wrap and falls through again:
// the wrap's input counted), and a stack of two (a lasting grain-grain
// contact). Soft contacts (k_n = 2000, the quick channel's).
TEST(Stability, GrainsOnTheRimOfTheSlot) {
  Scene s;
  s.species = {{"large", 1.0, 1.0}};
  s.contacts.default_law = linear(2000.0, 20.0, 0.5);
  ChannelSpec c;
  c.width = 8, c.height = 12, c.depth = 3, c.slot_width = 2;
  c.counts = {{"large", 7}};
  s.channel = c;
  const double m = sphere_mass(1.0);
  const double t_s = time_scale(2000.0, 20.0, m / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  ChannelProtocol protocol(sim);
  const double eq = 0.5 - m / 2000.0;  // centre height at rest on the plate
  // The stack: the bottom grain carries both weights, 2 m g / k_n into the
  // plate; the top one sits m g / k_n into it.
  const double stack = 0.5 - 2.0 * m / 2000.0;
  const std::vector<Vec3> at_rest = {{3.0, eq, 1.5},   {5.0, eq, 1.5},   {1.0, eq, 0.0},
                                     {3.001, eq, 0.0}, {4.999, eq, 0.0}, {6.5, stack, 1.5},
                                     {6.5, stack + 1.0 - m / 2000.0, 1.5}};
  Grains& g = sim.grains();
  for (std::size_t i = 0; i < g.size(); ++i) {
    g.set_position(i, at_rest[static_cast<std::size_t>(g.id[i])]);
    g.set_velocity(i, Vec3::Zero());
  }
  protocol.open();
  Watch w;
  w.max_overlap =
      0.01;  // resting: m g / k_n = 2.6e-4 d_p; falling through the slot touches nothing
  w.every = 20;
  w.inside = [](const Grains& gr, std::size_t i) { return gr.x[i] > 0.0 && gr.x[i] < 8.0; };
  const Record r = watch(sim, static_cast<long>(8.0 / sim.dt()), w);
  EXPECT_GE(protocol.discharged(), 2) << "the grains inside the rims should have fallen through";
  EXPECT_GT(r.wrap_work, 2.0 * m * 12.0 * 0.99) << "each pass through the wrap adds m g H";
  for (const std::int64_t id : {0, 1, 2, 5, 6}) {
    const std::size_t i = at(sim, id);
    EXPECT_NEAR(g.y[i], at_rest[static_cast<std::size_t>(id)].y(), 1e-6)
        << "grain " << id << " should rest where it was";
  }
  EXPECT_NEAR(g.x[at(sim, 0)], 3.0, 1e-9);
  EXPECT_NEAR(g.x[at(sim, 1)], 5.0, 1e-9);
  Scene forced = s;
  // Forced: grains placed by hand again in a fresh world, then 2% above the
  // stack's grain-grain limit.
  forced.run.time_step = 1.02 * stable_limit(2000.0, 20.0, m / 2.0);
  forced.run.time_step_fraction = 1.0;
  Simulation bad(forced);
  ChannelProtocol bad_protocol(bad);
  Grains& b = bad.grains();
  for (std::size_t i = 0; i < b.size(); ++i) {
    b.set_position(i, at_rest[static_cast<std::size_t>(b.id[i])]);
    b.set_velocity(i, Vec3::Zero());
  }
  bad_protocol.open();
  EXPECT_THROW(bad.advance(20000), HealthError);
  s.run.time_step = 0.1 * t_s * 1.001;
  EXPECT_THROW(Simulation{s}, SceneError);
}

// ---- an insert surrounded by a jammed bed ----------------------------------

// An insert (D = 3, coated with d = 1 spheres on the channel's lattice,
// channel.hpp coat_cylinder) at (4, 3) in a box 8 wide and 2.5 deep (walls at
// x = 0 and 8, a floor, periodic depth); 120 grains of d = 1 and 160 of 0.5
// poured from above it come to rest around, on and under it, jammed between
// the insert, the walls and the floor. k_n = 2e4 and gamma_n = 200 (dt =
// 3.5e-4 at the guard's step; softer than Silbert's to keep the test short).
// No grain gets into the coating: every centre stays outside the circle of
// the coating's centres, D/2 - 1/2 from the axis. The bed's weight, about 7
// layers (3.5 m g per column), presses a contact by about 1e-4 d_p; impacts
// from the fall (v <= 5) by v sqrt(m_eff / k_n) = 0.01 for a small pair, 2%
// of its diameter: the bound 5%.
TEST(Stability, InsertInAJammedBed) {
  const double k = 2e4, gamma_n = 200.0, D = 3.0, depth = 2.5;
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(8, 20, depth);
  s.box.periodic = {false, false, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},
             {"right", Vec3(8, 0, 0), Vec3(-1, 0, 0)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k, gamma_n, 0.5);
  RandomFill f;
  f.lo = Vec3(0, 5, 0), f.hi = Vec3(8, 18, depth);
  f.counts = {{"large", 120}, {"small", 160}};
  f.seed = 3;
  s.fills = {f};
  const double m_small = sphere_mass(0.5);
  const double t_s = time_scale(k, gamma_n, m_small / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  const Insert ins{4.0, 3.0, D};
  sim.add_body(SphereSetBody{"inserts", coat_cylinder(ins, depth, 1.0), 0.5});
  Watch w;
  w.max_overlap = 0.05;
  w.every = 100;
  const double rc = 0.5 * D - 0.5;
  w.inside = [&](const Grains& g, std::size_t i) {
    return g.x[i] > 0.0 && g.x[i] < 8.0 && g.y[i] > 0.0 &&
           std::hypot(g.x[i] - ins.x, g.y[i] - ins.height) > rc;
  };
  watch(sim, static_cast<long>(14.0 / sim.dt()), w);
  // Jammed: at rest (mean kinetic energy per grain below 1e-3 m g d of a
  // large grain, speeds ~0.04 sqrt(g d); the fall released ~5 m g d per grain),
  // with grains beside, on and under the insert.
  EXPECT_LT(sim.energies().kinetic() / 280.0, 1e-3 * sphere_mass(1.0));
  int beside = 0, on_top = 0, under = 0;
  const Grains& g = sim.grains();
  for (std::size_t i = 0; i < g.size(); ++i) {
    const double dx = std::abs(g.x[i] - ins.x);
    if (std::abs(g.y[i] - ins.height) < 1.0 && dx > 0.5 * D) ++beside;
    if (g.y[i] > ins.height + 0.5 * D && dx < 1.0) ++on_top;
    if (g.y[i] < ins.height - 0.5 * D && dx < 1.0) ++under;
  }
  EXPECT_GT(beside, 20);
  EXPECT_GT(on_top, 10);
  EXPECT_GT(under, 3);
  // The refused step, and the forced one 2% above the small grains' limit
  // against the floor and the coating (m_eff = m): the jammed bed goes bad.
  expect_guard_protects(s, t_s, "small-small", stable_limit(k, gamma_n, m_small), 20000);
}

// ---- the stability map's closed form ----------------------------------------

// bench_stability_map measures, with the engine, the largest stable dt /
// t_c0 of a grain resting on a floor against the damping ratio. The undamped
// limit is the classic omega0 dt = 2, dt / t_c0 = 2 / pi; at critical damping
// the closed form (contact/law.hpp) gives 2 (sqrt(2) - 1) / pi = 0.2637. The
// bisection (14 halvings of [1e-3, 0.7]: 4e-5) and the growth test (a factor
// 2 over 4000 steps, which a step 1e-3 above the limit exceeds by far) find
// each within 1%.
TEST(StabilityMap, UndampedLimitIsTwoOverPiAndCriticalDampingShrinksIt) {
  stability::Probe p;
  p.steps = 4000;
  p.zeta = 0.0;
  const stability::Limit undamped = stability::largest_stable_ratio(p, 14);
  EXPECT_FALSE(undamped.ceiling_stable);
  EXPECT_NEAR(undamped.ratio / (2.0 / kPi), 1.0, 0.01) << undamped.ratio;
  p.zeta = 1.0;
  const stability::Limit critical = stability::largest_stable_ratio(p, 14);
  EXPECT_NEAR(critical.ratio / (2.0 * (std::sqrt(2.0) - 1.0) / kPi), 1.0, 0.01) << critical.ratio;
  // The probe itself: a step 5% below the limit is stable, 5% above is not.
  p.zeta = 0.0;
  EXPECT_TRUE(stability::stable(p, 0.95 * 2.0 / kPi));
  EXPECT_FALSE(stability::stable(p, 1.05 * 2.0 / kPi));
}

// ---- the run-time health check ----------------------------------------------

// Each quantity trips on a real run gone bad, with the step, the grains and
// the value in the diagnostic; a healthy run of the same scene passes.
Scene resting_pair(double dt, double fraction) {
  Scene s = testing::empty_scene();
  s.gravity = Vec3(0, -1, 0);
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(2e5, 50.0, 0.5);
  s.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero()), grain(Vec3(0, -3.5, 0), Vec3::Zero())};
  s.run.time_step = dt;
  s.run.time_step_fraction = fraction;
  return s;
}

TEST(Health, UnstableStepTripsTheEnergyOrOverlapCheckNamingStepAndGrains) {
  const double m = sphere_mass(1.0);
  const double limit = stable_limit(2e5, 50.0, m / 2.0);
  // Healthy at the guard's step: 2000 steps, 20 checks.
  Simulation ok(resting_pair(0.1 * time_scale(2e5, 50.0, m / 2.0), 0.1));
  EXPECT_NO_THROW(ok.advance(2000));
  EXPECT_EQ(ok.health().checks(), 20);
  // 10% above the pair's limit: the stack's contact oscillation grows by a
  // factor per step, and a check stops the run within a few hundred steps.
  Simulation bad(resting_pair(1.1 * limit, 1.0));
  try {
    bad.advance(5000);
    FAIL() << "the unstable run was not stopped";
  } catch (const HealthError& e) {
    const HealthDiagnostic& d = e.diagnostic();
    EXPECT_TRUE(d.quantity == HealthQuantity::energy || d.quantity == HealthQuantity::overlap ||
                d.quantity == HealthQuantity::non_finite);
    EXPECT_EQ(d.step % 100, 0);
    EXPECT_GE(d.last_good_step, 0);
    EXPECT_LT(d.last_good_step, d.step);
    EXPECT_LT(d.step, 1000) << e.what();
    EXPECT_GT(d.value, d.bound) << e.what();
    ASSERT_FALSE(d.grains.empty());
    for (std::int64_t id : d.grains) EXPECT_TRUE(id == 0 || id == 1) << e.what();
    const std::string what = e.what();
    EXPECT_NE(what.find("at step " + std::to_string(d.step)), std::string::npos) << what;
    EXPECT_NE(what.find("stability limit"), std::string::npos) << what;
  }
}

// Overlap: grains placed overlapping by 30% of a diameter. The pair is pushed
// apart at once, but the first check (step 1 here) sees the overlap and names
// the pair. With the bound raised to 0.5 the same run passes that check.
TEST(Health, OverlapPastTheBoundNamesThePair) {
  Scene s = testing::empty_scene();
  s.contacts.default_law = linear(2e5, 50.0, 0.0);
  s.grains = {grain(Vec3(0, 0, 0), Vec3::Zero()), grain(Vec3(0.7, 0, 0), Vec3::Zero()),
              grain(Vec3(5, 0, 0), Vec3::Zero())};
  s.run.time_step = 1e-5;
  s.run.health.check_interval = 1;
  {
    Simulation sim(s);
    try {
      sim.step();
      FAIL() << "an overlap of 0.3 d passed the check";
    } catch (const HealthError& e) {
      const HealthDiagnostic& d = e.diagnostic();
      EXPECT_EQ(d.quantity, HealthQuantity::overlap);
      EXPECT_EQ(d.step, 1);
      EXPECT_NEAR(d.value, 0.3, 0.01);
      EXPECT_EQ(d.bound, 0.2);
      std::vector<std::int64_t> pair = d.grains;
      std::sort(pair.begin(), pair.end());
      EXPECT_EQ(pair, (std::vector<std::int64_t>{0, 1}));
      EXPECT_NE(std::string(e.what()).find("grains "), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("run.health.max_overlap = 0.2"), std::string::npos)
          << e.what();
    }
  }
  s.run.health.max_overlap = 0.5;
  Simulation sim(s);
  EXPECT_NO_THROW(sim.step());
}

// Non-finite: two grains squeezed between a floor and a roof 1.99 d_p apart
// at 1.5 times the integrator's limit, checked only every 1200 steps: their
// contacts cannot open, the oscillation grows by a factor of about 7 per step
// and overflows to infinity and NaN within some 400 steps. The neighbour
// search must not hang on grains at infinity (the run would never reach the
// check), and the check names both grains.
TEST(Health, NonFiniteStateNamesTheGrains) {
  Scene s = resting_pair(1.0, 1.0);
  s.walls.push_back({"roof", Vec3(0, -3.01, 0), Vec3(0, -1, 0)});
  const double m = sphere_mass(1.0);
  s.run.time_step = 1.5 * stable_limit(2e5, 50.0, m / 2.0);
  s.run.health.check_interval = 1200;
  Simulation sim(s);
  try {
    sim.advance(5000);
    FAIL() << "the run did not go bad";
  } catch (const HealthError& e) {
    const HealthDiagnostic& d = e.diagnostic();
    EXPECT_EQ(d.quantity, HealthQuantity::non_finite) << e.what();
    EXPECT_EQ(d.step, 1200);
    EXPECT_EQ(d.last_good_step, -1);
    EXPECT_EQ(d.value, 2.0);
    std::vector<std::int64_t> ids = d.grains;
    std::sort(ids.begin(), ids.end());
    EXPECT_EQ(ids, (std::vector<std::int64_t>{0, 1}));
    EXPECT_NE(std::string(e.what()).find("2 grains have a state that is NaN or infinite"),
              std::string::npos)
        << e.what();
  }
}

// Energy: the definition accounts for the wrap. A grain falls freely through a
// box periodic along gravity (height 10): every wrap adds m g 10 of potential
// energy, and the check, which subtracts it, passes through 20 wraps. The
// same fall with an energy kick the world cannot explain (the grain's speed
// doubled by hand between checks, as a broken integrator might) trips it.
TEST(Health, EnergyCheckCountsTheWrapAndCatchesAGain) {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(4, 10, 4);
  s.box.periodic = {true, true, true};
  s.gravity = Vec3(0, -1, 0);
  s.grains = {grain(Vec3(2, 5, 2), Vec3::Zero())};
  s.run.time_step = 3e-4;  // under the guard's limit for a pair of these grains
  s.run.health.check_interval = 10;
  {
    Simulation sim(s);
    // v grows to 20 in 20 time units, the fall is 200 = 20 wraps.
    EXPECT_NO_THROW(sim.advance(static_cast<long>(20.0 / 3e-4) / 10 * 10));  // ends at a check
    EXPECT_GE(sim.neighbor_search().wrap_counts()[1][0], 19);
    EXPECT_NEAR(sim.health().wrap_work(),
                sphere_mass(1.0) * 10.0 * sim.neighbor_search().wrap_counts()[1][0], 1e-9);
  }
  Simulation sim(s);
  sim.advance(static_cast<long>(5.0 / 3e-4) / 10 * 10);  // v = 5, at a check
  sim.grains().vy[0] *= 2.0;  // kinetic energy x 4 with no input
  try {
    sim.advance(10);
    FAIL() << "the energy gain passed the check";
  } catch (const HealthError& e) {
    EXPECT_EQ(e.diagnostic().quantity, HealthQuantity::energy);
    EXPECT_NEAR(e.diagnostic().value, 4.0, 0.05);  // M now / (M - G) = 4 KE / KE
    EXPECT_EQ(e.diagnostic().grains, (std::vector<std::int64_t>{0}));
    EXPECT_NE(std::string(e.what()).find("run.health.energy_growth = 2"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace granflow
