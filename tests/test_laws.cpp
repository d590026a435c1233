// One typed test over every contact law the engine runs (the registry,
// contact/laws.hpp, and the law types assembly picks from it: the linear law
// with and without limit_force, Hertz-Mindlin). A law added to the registry
// gets a LawCase row here and with it every check:
//   - action and reaction: the pair's forces on the two grains cancel, bit
//     for bit, and the torques obey the lever-arm identity of the loop;
//   - the binary head-on impact against the law's closed-form restitution;
//   - energy that never grows in a head-on and a grazing impact, elastic and
//     inelastic, with friction and spin (at any moment where the law's stored
//     energy is a potential, from before to after the impact in any case);
//   - the pair loop (the vectorised lanes where the law has them) against the
//     law called pair by pair over a brute-force search, on one and two
//     threads, with tangential history restored across a rebuild.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <limits>
#include <random>
#include <tuple>

#include "granflow/parallel.hpp"
#include "scene_builders.hpp"

namespace granflow {
namespace {

using testing::at;
using testing::grain;
using testing::sphere_mass;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A law type's specs for the checks and the restitution of a head-on impact
// of two unit grains at v0 that its closed form gives (NaN: none exists).
template <class L>
struct LawCase;

// kStoredEnergyIsAPotential: whether the law's elastic_energy() is the
// potential of its spring forces, so that the total energy may not grow at
// any moment of an impact (and not only from before to after it).
template <>
struct LawCase<LinearSpringDashpot> {
  static constexpr bool kStoredEnergyIsAPotential = true;
  static LinearSpringDashpot spec(bool elastic, double mu) {
    LinearSpringDashpot l;
    l.k_n = 2e5, l.gamma_n = elastic ? 0.0 : 60.0, l.mu = mu;
    return l;
  }
  static LinearSpringDashpot lattice() {
    LinearSpringDashpot l;
    l.k_n = 1e4, l.gamma_n = 5, l.mu = 0.3;
    return l;
  }
  // exp(-beta pi / omega), LAMMPS's convention.
  static double restitution(const LinearSpringDashpot& l, double m_eff) {
    const double omega0 = std::sqrt(l.k_n / m_eff), beta = 0.5 * l.gamma_n.value();
    return std::exp(-beta * std::numbers::pi / std::sqrt(omega0 * omega0 - beta * beta));
  }
};

template <>
struct LawCase<LimitedLinearSpringDashpot> {
  static constexpr bool kStoredEnergyIsAPotential = true;
  static LinearSpringDashpot spec(bool elastic, double mu) {
    LinearSpringDashpot l = LawCase<LinearSpringDashpot>::spec(elastic, mu);
    l.limit_force = true;
    return l;
  }
  static LinearSpringDashpot lattice() {
    LinearSpringDashpot l = LawCase<LinearSpringDashpot>::lattice();
    l.limit_force = true;
    return l;
  }
  // exp(-beta t_c), t_c = 2 atan(omega / beta) / omega (Schwager and Poeschel).
  static double restitution(const LinearSpringDashpot& l, double m_eff) {
    const double omega0 = std::sqrt(l.k_n / m_eff), beta = 0.5 * l.gamma_n.value();
    const double omega = std::sqrt(omega0 * omega0 - beta * beta);
    return std::exp(-beta * 2.0 * std::atan2(omega, beta) / omega);
  }
};

// Hertz-Mindlin's tangential spring is the total displacement times a
// stiffness that follows the overlap (k_t = 8 G* sqrt(R* delta)), so
// 1/2 k_t xi^2 is no potential: it rises and falls with delta at fixed xi.
// And at the first step of a sliding contact, where k_t is near zero, the
// Coulomb reset xi = -(f_t + c_t v_t) / k_t (LAMMPS's) stores about
// (c_t v_t)^2 / (2 k_t): in a spinning impact with e = 0.7, mu = 0.3 the
// bookkeeping total rises 1.1% for a moment, while the energy after the
// impact is 10% below the energy before. Only before and after are compared.
template <>
struct LawCase<HertzMindlin> {
  static constexpr bool kStoredEnergyIsAPotential = false;
  static HertzMindlin spec(bool elastic, double mu) {
    HertzMindlin h;
    h.youngs_modulus = 1e7, h.restitution = elastic ? 1.0 : 0.7, h.mu = mu;
    return h;
  }
  static HertzMindlin lattice() {
    HertzMindlin h;
    h.youngs_modulus = 1e5, h.restitution = 0.8, h.mu = 0.3;
    return h;
  }
  // Elastic: 1. Tsuji's damping gives the chosen e only approximately for
  // Hertz's nonlinear spring: no closed form to hold it to.
  static double restitution(const HertzMindlin& h, double /*m_eff*/) {
    return h.restitution == 1.0 ? 1.0 : kNaN;
  }
};

template <class L>
class Law : public ::testing::Test {};
// Every law type of the registry (contact/laws.hpp), and each needs its LawCase.
template <class Tuple>
struct TypesOf;
template <class... L>
struct TypesOf<std::tuple<L...>> {
  using type = ::testing::Types<L...>;
};
using Laws = TypesOf<LawTypes>::type;
TYPED_TEST_SUITE(Law, Laws);

// Two unit grains at `offset` apart along x (plus `side` across), closing at
// v0 along x, with spins.
template <class Spec>
Simulation pair_scene(const Spec& spec, double v0, double side, double dt, bool spin) {
  Scene s = testing::empty_scene();
  s.contacts.default_law = spec;
  s.run.time_step = dt;
  const Vec3 w = spin ? Vec3(3.0, -2.0, 5.0) : Vec3::Zero();
  s.grains = {grain(Vec3(-0.5005, -0.5 * side, 0), Vec3(0.5 * v0, 0, 0), 1.0, 1.0, w),
              grain(Vec3(0.5005, 0.5 * side, 0), Vec3(-0.5 * v0, 0, 0), 1.0, 1.0, -0.5 * w)};
  return Simulation(s);
}

TYPED_TEST(Law, ActionEqualsReactionAndTorquesShareTheirLeverArms) {
  const auto spec = LawCase<TypeParam>::spec(false, 0.4);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> u(0.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    Scene s = testing::empty_scene();
    s.contacts.default_law = spec;
    const Vec3 n = Vec3(u(rng), u(rng), u(rng)).normalized();
    const double d0 = 1.0, d1 = 0.6, overlap = 0.002;
    const Vec3 x1(0.1, -0.2, 0.3), x0 = x1 + (0.5 * (d0 + d1) - overlap) * n;
    s.species = {{"a", d0, 1.0}, {"b", d1, 2.0}};
    auto a = grain(x0, Vec3(u(rng), u(rng), u(rng)), d0, 1.0, 5.0 * Vec3(u(rng), u(rng), u(rng)));
    auto b = grain(x1, Vec3(u(rng), u(rng), u(rng)), d1, 2.0, 5.0 * Vec3(u(rng), u(rng), u(rng)));
    a.species = "a", b.species = "b";
    s.grains = {a, b};
    Simulation sim(s);  // the forces at the start
    const Grains& g = sim.grains();
    const std::size_t i = at(sim, 0), j = at(sim, 1);
    EXPECT_EQ(g.force(i), -g.force(j)) << "trial " << trial;
    // The loop's torques are -r n x f_t on each grain (law.hpp): parallel,
    // in the ratio of the radii, and with the force's moment about the
    // other centre they leave delta n x f_t = -delta t_i / r_i.
    const double ri = 0.5 * d0, rj = 0.5 * d1, scale = g.force(i).norm();
    ASSERT_GT(scale, 0.0);
    EXPECT_LT((rj * g.torque(i) - ri * g.torque(j)).norm(), 1e-12 * scale) << "trial " << trial;
    const Vec3 residual =
        g.torque(i) + g.torque(j) + (g.position(i) - g.position(j)).cross(g.force(i));
    EXPECT_LT((residual - overlap * g.torque(i) / ri).norm(), 1e-9 * scale) << "trial " << trial;
  }
}

TYPED_TEST(Law, HeadOnImpactHasTheClosedFormRestitution) {
  for (const bool elastic : {true, false}) {
    const auto spec = LawCase<TypeParam>::spec(elastic, 0.0);
    const double e = LawCase<TypeParam>::restitution(spec, sphere_mass(1.0) / 2.0);
    if (std::isnan(e)) continue;
    const double v0 = 1.0;
    Simulation sim = pair_scene(spec, v0, 0.0, 2e-6, false);
    const auto gap = [&] {
      return (sim.grains().position(at(sim, 1)) - sim.grains().position(at(sim, 0))).norm() - 1.0;
    };
    bool touched = false;
    for (int s = 0; s < 10'000'000 && !(touched && gap() > 0.0); ++s) {
      sim.step();
      touched = touched || gap() < 0.0;
    }
    const double parting = sim.grains().vx[at(sim, 1)] - sim.grains().vx[at(sim, 0)];
    // dt = t_c / 2600 or less: the jumps of the damping force at the ends
    // cost at most gamma dt (1 + 1/e) of e (test_impact.cpp); 1e-3.
    EXPECT_NEAR(parting / v0 / e, 1.0, 1e-3) << (elastic ? "elastic" : "inelastic");
  }
}

TYPED_TEST(Law, EnergyNeverGrowsInAnImpact) {
  for (const bool elastic : {true, false}) {
    for (const double side : {0.0, 0.7}) {  // head-on; grazing (impact parameter 0.7 d)
      const auto spec = LawCase<TypeParam>::spec(elastic, 0.3);
      Simulation sim = pair_scene(spec, 1.0, side, 2e-6, true);
      const double e0 = sim.energies().total();
      double most = e0;
      const auto apart = [&] {
        return (sim.grains().position(at(sim, 1)) - sim.grains().position(at(sim, 0))).norm() > 1.0;
      };
      bool touched = false;
      for (int s = 0; s < 10'000'000 && !(touched && apart()); ++s) {
        sim.step();
        touched = touched || !apart();
        most = std::max(most, sim.energies().total());
      }
      ASSERT_TRUE(touched);
      const std::string what =
          std::string(elastic ? "elastic" : "inelastic") + (side > 0.0 ? ", grazing" : ", head-on");
      // Velocity Verlet's energy error is O((omega dt)^2) ~ 1e-5 here.
      EXPECT_LE(sim.energies().total(), e0 * (1.0 + 1e-4)) << what << ": after the impact";
      if (LawCase<TypeParam>::kStoredEnergyIsAPotential) {
        EXPECT_LE(most, e0 * (1.0 + 1e-4)) << what << ": during the impact";
      }
      if (!elastic) {
        EXPECT_LT(sim.energies().total(), 0.99 * e0) << what;
      }
    }
  }
}

// The pair loop against the law called pair by pair over every pair of
// grains (brute force), with the tangential history the term held: the
// list, the image shifts, the lanes of the vectorised loop (the linear laws)
// or the row loop (Hertz-Mindlin), and the reactions on both grains, on one
// thread and on two.
TYPED_TEST(Law, PairLoopEqualsTheLawPairByPair) {
  using L = TypeParam;
  const auto law = LawCase<L>::lattice();
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    // A compressed lattice, periodic on every axis, every grain overlapping
    // its six neighbours (across the faces too), two densities, random
    // velocities and spins: it springs apart, sliding, for 60 steps.
    constexpr int kSide = 16;
    constexpr double kSpacing = 0.97;
    Scene s = testing::empty_scene();
    s.box.lo = Vec3::Zero(), s.box.hi = Vec3::Constant(kSide * kSpacing);
    s.box.periodic = {true, true, true};
    s.contacts.default_law = law;
    s.run.time_step = 2e-4;
    std::mt19937_64 rng(4);
    std::normal_distribution<double> u(0.0, 1.0);
    for (int a = 0; a < kSide; ++a)
      for (int b = 0; b < kSide; ++b)
        for (int c = 0; c < kSide; ++c) {
          const Vec3 x =
              kSpacing * Vec3(a + 0.5, b + 0.5, c + 0.5) + 0.01 * Vec3(u(rng), u(rng), u(rng));
          s.grains.push_back(grain(x, Vec3(u(rng), u(rng), u(rng)), 1.0,
                                   (a + b + c) % 2 ? 1.0 : 2.5,
                                   5.0 * Vec3(u(rng), u(rng), u(rng))));
        }
    Simulation sim(s);
    ASSERT_EQ(threads_for(sim.grains().size()), threads) << "the loops must really split";
    sim.advance(60);
    HistoryStash h;
    sim.terms()[0]->export_history(sim.grains(), h);
    sim.refresh_forces();  // rebuilds (restoring that history) and recomputes
    const Grains& g = sim.grains();
    const Vec3 len = s.box.length();
    const typename L::Params p = L::params(law);
    std::vector<Vec3> f(g.size(), Vec3::Zero()), t(g.size(), Vec3::Zero());
    std::size_t touching = 0, with_history = 0, across_faces = 0;
    double scale = 0.0;
    for (std::size_t i = 0; i < g.size(); ++i)
      for (std::size_t j = i + 1; j < g.size(); ++j) {
        Vec3 d = g.position(i) - g.position(j);
        bool across = false;
        for (int a = 0; a < 3; ++a) {
          const double wraps = std::round(d[a] / len[a]);
          d[a] -= len[a] * wraps, across = across || wraps != 0.0;
        }
        const double rs = g.radius[i] + g.radius[j], r = d.norm();
        if (r >= rs) continue;
        across_faces += across;
        ContactState c;
        c.n = d / r, c.delta = rs - r, c.dt = sim.dt();
        c.v_rel =
            g.velocity(i) - g.velocity(j) -
            (g.radius[i] * g.angular_velocity(i) + g.radius[j] * g.angular_velocity(j)).cross(c.n);
        c.m_eff = g.mass[i] * g.mass[j] / (g.mass[i] + g.mass[j]);
        c.r_eff = g.radius[i] * g.radius[j] / rs;
        Vec3 xi = h.find(g.id[i], g.id[j]);
        if (xi.isZero(0.0)) xi = -h.find(g.id[j], g.id[i]);
        with_history += !xi.isZero(0.0);
        const ContactForce cf = contact_force<L, true>(p, c, xi);
        const Vec3 nxf = c.n.cross(cf.f_t);
        f[i] += cf.f, f[j] -= cf.f;
        t[i] -= g.radius[i] * nxf, t[j] -= g.radius[j] * nxf;
        scale = std::max(scale, cf.f.norm());
        ++touching;
      }
    ASSERT_GT(touching, 2000u);
    ASSERT_GT(with_history, 1000u);
    ASSERT_GT(across_faces, 100u) << "pairs through the periodic faces (image shifts)";
    for (std::size_t i = 0; i < g.size(); ++i) {
      ASSERT_LT((g.force(i) - f[i]).norm(), 1e-10 * scale)
          << "grain " << g.id[i] << ", " << threads << " threads";
      ASSERT_LT((g.torque(i) - t[i]).norm(), 1e-10 * scale)
          << "grain " << g.id[i] << ", " << threads << " threads";
    }
  }
  omp_set_num_threads(1);
}

}  // namespace
}  // namespace granflow
