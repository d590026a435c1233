#include "granflow/health.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "granflow/simulation.hpp"

namespace granflow {
namespace {

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

std::string vec(double x, double y, double z) {
  // Appended piece by piece: GCC 12 warns falsely (-Wrestrict) on "(" + std::string.
  std::string out = "(";
  out.append(num(x)).append(", ").append(num(y)).append(", ").append(num(z));
  return out.append(")");
}

std::string ids(const std::vector<std::int64_t>& v) {
  std::string out;
  for (std::int64_t id : v) {
    if (!out.empty()) out += ", ";
    out += std::to_string(id);
  }
  return out;
}

std::string what_of(const HealthDiagnostic& d) {
  std::string s = "the run went bad at step " + std::to_string(d.step) + " (t = " + num(d.time);
  s += d.last_good_step >= 0
           ? "; the last good check was at step " + std::to_string(d.last_good_step)
           : std::string("; the first check since the world was set up");
  return s + "): " + health_quantity_name(d.quantity) + ": " + d.detail;
}

bool finite3(double a, double b, double c) {
  return std::isfinite(a) && std::isfinite(b) && std::isfinite(c);
}

}  // namespace

const char* health_quantity_name(HealthQuantity q) {
  switch (q) {
    case HealthQuantity::non_finite: return "non-finite";
    case HealthQuantity::overlap: return "overlap";
    case HealthQuantity::energy: return "energy";
  }
  return "?";
}

HealthError::HealthError(HealthDiagnostic d) : std::runtime_error(what_of(d)), d_(std::move(d)) {}

HealthTally HealthMonitor::tally(const Simulation& sim) {
  const Grains& g = sim.grains();
  const Vec3 grav = sim.scene().gravity;
  const std::size_t n = g.size();
  // Over ranks, the rank's own grains only (its ghosts are another's).
  std::vector<char> own;
  const bool split = sim.hooks() != nullptr && sim.hooks()->health_share(g, own);

  // One pass: finiteness, and the energies of Simulation::energies() with
  // the grains of largest kinetic energy.
  HealthTally t;
  t.fastest.fill({-1.0, -1});
  for (std::size_t i = 0; i < n; ++i) {
    if (split && !own[i]) continue;
    const bool x_ok = finite3(g.x[i], g.y[i], g.z[i]);
    const bool v_ok = finite3(g.vx[i], g.vy[i], g.vz[i]);
    const bool w_ok = finite3(g.wx[i], g.wy[i], g.wz[i]);
    if (!(x_ok && v_ok && w_ok)) {
      if (t.bad.size() < HealthTally::kBadListed) t.bad.push_back(g.id[i]);
      if (t.bad_count++ == 0)
        t.first_bad = "grain " + std::to_string(g.id[i]) + " has " +
                      (!x_ok   ? "position " + vec(g.x[i], g.y[i], g.z[i])
                       : !v_ok ? "velocity " + vec(g.vx[i], g.vy[i], g.vz[i])
                               : "angular velocity " + vec(g.wx[i], g.wy[i], g.wz[i]));
      continue;
    }
    const double ke =
        0.5 * g.mass[i] * (g.vx[i] * g.vx[i] + g.vy[i] * g.vy[i] + g.vz[i] * g.vz[i]) +
        0.5 / g.inv_inertia[i] * (g.wx[i] * g.wx[i] + g.wy[i] * g.wy[i] + g.wz[i] * g.wz[i]);
    const double pe = -g.mass[i] * (grav.x() * g.x[i] + grav.y() * g.y[i] + grav.z() * g.z[i]);
    t.kinetic += ke;
    t.potential += pe;
    t.magnitude += std::abs(pe);
    if (ke > t.fastest[2].first) {
      t.fastest[2] = {ke, g.id[i]};
      std::sort(t.fastest.begin(), t.fastest.end(),
                [](const auto& a, const auto& b) { return a.first > b.first; });
    }
  }
  // The contacts only where every grain is finite (a NaN fails the check first).
  if (t.bad_count == 0) {
    const ContactStats c = sim.contact_stats(split ? &own : nullptr);
    t.elastic = c.elastic_energy;
    t.max_overlap_ratio = c.max_overlap_ratio;
    t.worst_a = c.worst_a, t.worst_b = c.worst_b;
    t.worst_term = c.worst_term ? c.worst_term : "?";
  }
  t.wrapped = sim.neighbor_search().wrap_masses();
  if (split) sim.hooks()->combine_health(t);
  return t;
}

void HealthMonitor::check(const Simulation& sim) {
  ++checks_;
  const HealthTally t = tally(sim);
  if (t.bad_count > 0) {
    HealthDiagnostic d;
    d.quantity = HealthQuantity::non_finite;
    d.value = static_cast<double>(t.bad_count);
    d.grains = t.bad;
    d.detail = std::to_string(t.bad_count) +
               (t.bad_count == 1 ? " grain has" : " grains have") +
               " a state that is NaN or infinite (ids " + ids(t.bad) +
               (t.bad_count > static_cast<std::int64_t>(t.bad.size()) ? ", ..." : "") + "); " +
               t.first_bad;
    fail(sim, std::move(d));
  }

  if (t.max_overlap_ratio > spec_.max_overlap) {
    HealthDiagnostic d;
    d.quantity = HealthQuantity::overlap;
    d.value = t.max_overlap_ratio;
    d.bound = spec_.max_overlap;
    d.grains = {t.worst_a};
    std::string who = "grain " + std::to_string(t.worst_a);
    if (t.worst_b >= 0) {
      d.grains.push_back(t.worst_b);
      who = "grains " + std::to_string(t.worst_a) + " and " + std::to_string(t.worst_b);
    } else {
      who += " and a static body";
    }
    d.detail = "the overlap of " + who + " (" + t.worst_term + ") is " +
               num(t.max_overlap_ratio) +
               " of the smaller diameter, above run.health.max_overlap = " + num(spec_.max_overlap);
    fail(sim, std::move(d));
  }

  // The potential energy the periodic wraps added since the last check.
  const Vec3 grav = sim.scene().gravity;
  const auto& wrapped = t.wrapped;
  const Vec3 len = sim.neighbor_search().box().length();
  if (referenced_) {
    for (int a = 0; a < 3; ++a) {
      const double up = wrapped[a][0] - wrap_mass_[a][0];    // carried by +L (from below lo)
      const double down = wrapped[a][1] - wrap_mass_[a][1];  // carried by -L (from above hi)
      wrap_work_ += -grav[a] * len[a] * (up - down);
    }
  }
  wrap_mass_ = wrapped;
  const double mechanical = t.kinetic + t.elastic;
  const double adjusted = mechanical + t.potential - wrap_work_;
  last_adjusted_ = adjusted;
  if (!referenced_) {
    referenced_ = true;
    wrap_work_ = 0.0;
    last_adjusted_ = e_min_ = mechanical + t.potential;
    e_min_step_ = sim.step_index();
    last_good_ = sim.step_index();
    return;
  }
  const double gain = adjusted - e_min_;
  const double roundoff = 1e-9 * (mechanical + t.magnitude);
  if (gain > roundoff && mechanical > spec_.energy_growth * (mechanical - gain)) {
    HealthDiagnostic d;
    d.quantity = HealthQuantity::energy;
    d.value = gain < mechanical ? mechanical / (mechanical - gain) : INFINITY;
    d.bound = spec_.energy_growth;
    std::string top;
    for (const auto& [e, id] : t.fastest) {
      if (id < 0) continue;
      d.grains.push_back(id);
      if (!top.empty()) top += ", ";
      top += std::to_string(id);
      top += " (" + num(e) + ")";
    }
    d.detail = "the energy grew without input: the total energy (kinetic + elastic + potential, "
               "less " + num(wrap_work_) + " the periodic wrap added) is " + num(gain) +
               " above its lowest value (at step " + std::to_string(e_min_step_) +
               "), so the mechanical energy now, kinetic " + num(t.kinetic) + " + elastic " +
               num(t.elastic) + ", is " +
               (std::isfinite(d.value)
                    ? num(d.value) + " times what it would be without the gain"
                    : std::string("less than the gain (the rest went into potential energy: grains "
                                  "thrown up)")) +
               ", above run.health.energy_growth = " + num(spec_.energy_growth) +
               "; the grains of largest kinetic energy: " + top;
    fail(sim, std::move(d));
  }
  if (adjusted < e_min_) e_min_ = adjusted, e_min_step_ = sim.step_index();
  last_good_ = sim.step_index();
}

void HealthMonitor::fail(const Simulation& sim, HealthDiagnostic d) const {
  d.step = sim.step_index();
  d.time = sim.time();
  d.last_good_step = last_good_;
  // Where the step stands against the integrator's limit: the likeliest cause.
  const TimeStepReport& r = sim.time_step_report();
  if (!r.pairs.empty()) {
    const PairTiming& p = r.pairs[r.shortest];
    const double ratio = r.dt / r.stable_dt_max();
    d.detail += ". run.time_step " + num(r.dt) + " is " + num(ratio) +
                " x the integrator's stability limit " + num(r.stable_dt_max()) + " for " + p.a +
                "-" + p.b + " contacts" +
                (ratio > 1.0 ? ": lower run.time_step (and run.time_step_fraction)"
                             : ": look for grains placed overlapping, impacts too fast for the "
                               "contact stiffness, or a stiffer contact than the guard knows");
  }
  throw HealthError(std::move(d));
}

}  // namespace granflow
