// The error of one collision against the closed form as dt / t_c shrinks,
// measured with the engine itself (bench_accuracy prints it; tests/
// test_accuracy.cpp asserts the observed orders).
//
// The collision: two grains head-on, frictionless, no gravity, approach speed
// v0, the linear spring-dashpot law (LAMMPS convention: f_n = k_n delta +
// m_eff gamma_n delta'). The overlap obeys delta'' + 2 zeta omega0 delta' +
// omega0^2 delta = 0 (omega0^2 = k_n / m_eff, zeta = gamma_n / (2 omega0)),
// so the contact lasts t_c = pi / (omega0 sqrt(1 - zeta^2)) and the grains
// part with e = exp(-zeta omega0 t_c) (tests/test_impact.cpp, docs/
// stability.md). The default is the guard's stiffest pair of the paper's
// contact model: two small grains (d = 1/2, density 1, m_eff = pi / 96) at
// k_n = 2e5, gamma_n = 50, so zeta = 0.0101, e = 0.9687, t_c = 1.271e-3.
//
// The error depends on where in a step the contact opens and where it
// closes: the normal force jumps by m_eff gamma_n v there, and the step that
// holds a jump takes it at the wrong time by up to a step. When t_c / dt is a
// whole number the two jumps fall at the same phase and their errors add
// coherently (at dt / t_c = 0.01 exactly the restitution error is 6 times
// what it is at 0.0099), so a nominal ratio r is run at `spreads` steps with
// t_c / dt spread evenly over [1/r - 1/2, 1/r + 1/2], each at `phases`
// offsets of the contact's start within a step (the initial gap is
// v0 (10 + j / phases) dt); the error is the RMS over those runs, and the
// largest is kept too.
//
// Duration: from the linearly interpolated zero crossings of the overlap
// (as test_impact does); restitution: separation speed over v0, read a few
// steps after the contact ended.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "granflow/simulation.hpp"

namespace granflow::collision {

struct Probe {
  double diameter = 0.5;  // both grains, density 1
  double k_n = 2e5;
  double gamma_n = 50.0;
  double v0 = 1.0;        // approach speed [sqrt(g d_p)]
  int phases = 16;        // contact starts per dt, spread over one step
  int spreads = 8;        // steps per nominal dt / t_c, t_c / dt spread over one
};

inline double m_eff(const Probe& p) {
  return 0.5 * std::numbers::pi / 6.0 * p.diameter * p.diameter * p.diameter;
}
inline double omega0(const Probe& p) { return std::sqrt(p.k_n / m_eff(p)); }
inline double zeta(const Probe& p) { return p.gamma_n / (2.0 * omega0(p)); }
// The closed forms of the damped linear oscillator.
inline double duration(const Probe& p) {
  return std::numbers::pi / (omega0(p) * std::sqrt(1.0 - zeta(p) * zeta(p)));
}
inline double restitution(const Probe& p) { return std::exp(-zeta(p) * omega0(p) * duration(p)); }

struct Impact {
  double duration = 0.0;
  double restitution = 0.0;
};

// One impact at dt = ratio x t_c, the contact starting `phase` (in [0, 1)) of a
// step after the tenth step.
inline Impact impact(const Probe& p, double ratio, double phase) {
  const double dt = ratio * duration(p);
  const double d = p.diameter;
  const double gap = p.v0 * (10.0 + phase) * dt;
  Scene s;
  s.name = "collision-probe";
  s.box.lo = Vec3(-4, -4, -4);
  s.box.hi = Vec3(4, 4, 4);
  s.gravity = Vec3::Zero();
  s.species = {{"grain", d, 1.0}};
  LinearSpringDashpot law;
  law.k_n = p.k_n;
  law.gamma_n = p.gamma_n;
  law.mu = 0.0;
  s.contacts.default_law = law;
  ExplicitGrain a, b;
  a.diameter = b.diameter = d;
  a.position = Vec3(-0.5 * (d + gap), 0, 0);
  b.position = Vec3(0.5 * (d + gap), 0, 0);
  a.velocity = Vec3(0.5 * p.v0, 0, 0);
  b.velocity = Vec3(-0.5 * p.v0, 0, 0);
  s.grains = {a, b};
  s.run.time_step = dt;
  s.run.time_step_fraction = 1.0;  // the ladder goes past the guard's default 0.1
  s.run.health.check_interval = 0;
  Simulation sim(s);
  const Grains& g = sim.grains();
  auto overlap = [&] {
    const std::size_t i = g.index_of_id[0], j = g.index_of_id[1];
    return d - (g.position(j) - g.position(i)).norm();
  };
  double prev = overlap(), t_start = -1.0, t_end = -1.0;
  const long limit = 40 + static_cast<long>(20.0 / ratio);
  for (long k = 0; k < limit && t_end < 0.0; ++k) {
    sim.step();
    const double now = overlap();
    if (prev <= 0.0 && now > 0.0 && t_start < 0.0) t_start = sim.time() - dt * now / (now - prev);
    if (prev > 0.0 && now <= 0.0 && t_start >= 0.0) t_end = sim.time() - dt * now / (now - prev);
    prev = now;
  }
  sim.advance(2);  // apart: no force, the speed is final
  const std::size_t i = g.index_of_id[0], j = g.index_of_id[1];
  Impact out;
  out.duration = t_end > t_start && t_start >= 0.0 ? t_end - t_start : std::nan("");
  out.restitution = (g.vx[j] - g.vx[i]) / p.v0;
  return out;
}

struct Errors {
  double ratio = 0.0;                  // dt / t_c
  double restitution_rms = 0.0;        // RMS over phases of |e - e_exact| / e_exact
  double restitution_max = 0.0;
  double duration_rms = 0.0;           // same for t_c
  double duration_max = 0.0;
};

inline Errors errors(const Probe& p, double ratio) {
  const double e = restitution(p), t_c = duration(p);
  Errors out;
  out.ratio = ratio;
  const int n = p.phases * p.spreads;
  for (int s = 0; s < p.spreads; ++s) {
    const double r = 1.0 / (1.0 / ratio + (s + 0.5) / p.spreads - 0.5);
    for (int k = 0; k < p.phases; ++k) {
      const Impact i = impact(p, r, (k + 0.5) / p.phases);
      const double de = std::abs(i.restitution - e) / e, dt = std::abs(i.duration - t_c) / t_c;
      out.restitution_rms += de * de, out.duration_rms += dt * dt;
      out.restitution_max = std::max(out.restitution_max, de);
      out.duration_max = std::max(out.duration_max, dt);
    }
  }
  out.restitution_rms = std::sqrt(out.restitution_rms / n);
  out.duration_rms = std::sqrt(out.duration_rms / n);
  return out;
}

// Least-squares slope of log(y) against log(x): the observed order.
inline double log_log_slope(const std::vector<double>& x, const std::vector<double>& y) {
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  const double n = static_cast<double>(x.size());
  for (std::size_t k = 0; k < x.size(); ++k) {
    const double lx = std::log(x[k]), ly = std::log(y[k]);
    sx += lx, sy += ly, sxx += lx * lx, sxy += lx * ly;
  }
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

// The fit y = a1 x + a2 x^q, first order plus order q (the undamped
// contact's: 3 for the restitution, 2 for the duration), that minimises the
// relative residuals sum ((a1 x + a2 x^q) / y - 1)^2 (a linear least-squares
// problem in a1, a2). When one coefficient comes out negative the other term
// alone is fitted, so that the model stays increasing in x.
struct TwoTermFit {
  double a1 = 0.0, a2 = 0.0, q = 2.0;
  double at(double x) const { return a1 * x + a2 * std::pow(x, q); }
};

inline TwoTermFit fit_two_term(const std::vector<double>& x, const std::vector<double>& y,
                               double q) {
  double s11 = 0, s12 = 0, s22 = 0, b1 = 0, b2 = 0;
  for (std::size_t k = 0; k < x.size(); ++k) {
    const double u = x[k] / y[k], v = std::pow(x[k], q) / y[k];
    s11 += u * u, s12 += u * v, s22 += v * v, b1 += u, b2 += v;
  }
  const double det = s11 * s22 - s12 * s12;
  TwoTermFit f;
  f.q = q;
  if (x.size() >= 2 && det > 0.0) {
    f.a1 = (b1 * s22 - b2 * s12) / det;
    f.a2 = (s11 * b2 - s12 * b1) / det;
  }
  if (x.size() < 2 || det <= 0.0 || f.a1 < 0.0 || f.a2 < 0.0) {
    // One term: the better (in the same residuals) of a1 x alone and a2 x^2 alone.
    const TwoTermFit one{s11 > 0 ? b1 / s11 : 0.0, 0.0, q}, two{0.0, s22 > 0 ? b2 / s22 : 0.0, q};
    auto residual = [&](const TwoTermFit& m) {
      double r = 0;
      for (std::size_t k = 0; k < x.size(); ++k)
        r += (m.at(x[k]) / y[k] - 1) * (m.at(x[k]) / y[k] - 1);
      return r;
    };
    f = residual(one) <= residual(two) ? one : two;
  }
  return f;
}

}  // namespace granflow::collision
