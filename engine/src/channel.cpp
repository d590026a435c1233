#include "granflow/channel.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "granflow/channel_geometry.hpp"
#include "granflow/measure/bed.hpp"

namespace granflow {

double settle_energy_unit(const Scene& s) {
  const Species* largest = nullptr;
  for (const Species& sp : s.species)
    if (!largest || sp.diameter > largest->diameter) largest = &sp;
  if (!largest) return 1.0;
  const double d = largest->diameter;
  return std::numbers::pi / 6.0 * d * d * d * largest->density * s.gravity.norm() * d;
}

ChannelProtocol::ChannelProtocol(Simulation& sim)
    : sim_(sim), spec_(*sim.scene().channel), settle_start_(sim.time()) {}

std::int64_t ChannelProtocol::settle_check_steps() const {
  return std::max<std::int64_t>(1, std::llround(spec_.settle_check_interval / sim_.dt()));
}

bool ChannelProtocol::covered() const { return sim_.box().periodic[1]; }

Box ChannelProtocol::covered_box() const { return *sim_.layout().covered_box; }

void ChannelProtocol::cover() { sim_.set_boundaries(covered_box(), sim_.boundary_state()); }

SettleReport ChannelProtocol::assess() const {
  const Scene& s = sim_.scene();
  const double d = largest_species_diameter(s);
  SettleReport rep;
  rep.threshold = spec_.settle_kinetic_energy * settle_energy_unit(s);
  rep.grains = sim_.grains().size();
  rep.time = sim_.time() - settle_start_;
  // The roof closes once no grain is within one diameter of H (none would
  // land inside the bed when y becomes periodic, or touch the roof at once).
  if (!covered()) {
    const Grains& g = sim_.grains();
    const double top = g.size() ? *std::max_element(g.y.begin(), g.y.end()) : 0.0;
    rep.cover_due = top < spec_.height - d;
  }
  rep.covered = covered() || rep.cover_due;
  rep.kinetic_per_grain = sim_.energies().kinetic() / static_cast<double>(rep.grains);
  rep.settled = rep.covered && rep.kinetic_per_grain < rep.threshold;
  if (rep.settled && !rep.cover_due) rep.bed_height = bed_height(sim_);
  rep.timed_out = !rep.settled && rep.time > spec_.settle_max_time;
  return rep;
}

bool ChannelProtocol::settle_check(SettleReport& rep) {
  rep = assess();
  return apply(rep);
}

bool ChannelProtocol::apply(SettleReport& rep) {
  if (rep.cover_due) {
    cover();
    if (rep.settled) rep.bed_height = bed_height(sim_);  // in the covered box's grain order
  }
  if (rep.settled) return true;
  if (rep.timed_out)
    throw std::runtime_error(
        "channel.settle_max_time: the bed did not settle within " +
        std::to_string(spec_.settle_max_time) + ": mean kinetic energy per grain " +
        std::to_string(rep.kinetic_per_grain) + " (criterion " + std::to_string(rep.threshold) +
        ", channel.settle_kinetic_energy x m g d of a large grain)" +
        (rep.covered ? std::string()
                     : std::string("; the fill never came down below the channel height less one "
                                   "diameter, where the roof closes")));
  return false;
}

SettleReport ChannelProtocol::settle(
    const std::function<void(const Simulation&, double)>& progress) {
  settle_start_ = sim_.time();
  const std::int64_t every = settle_check_steps();
  SettleReport rep;
  for (;;) {
    sim_.advance(every);
    const bool settled = settle_check(rep);
    if (progress) progress(sim_, rep.kinetic_per_grain);
    if (settled) return rep;
  }
}

std::size_t ChannelProtocol::place_inserts() {
  if (spec_.inserts.empty()) return 0;
  Grains& g = sim_.grains();
  std::vector<char> drop(g.size(), 0);
  std::size_t removed = 0;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (const Insert& ins : spec_.inserts) {
      const double reach = 0.5 * ins.diameter + spec_.removal_margin;
      const double dx = g.x[i] - ins.x, dy = g.y[i] - ins.height;
      if (dx * dx + dy * dy < reach * reach) {
        drop[i] = 1;
        ++removed;
        break;
      }
    }
  sim_.remove_grains(drop);
  sim_.add_body(*sim_.layout().inserts);
  inserts_placed_ = true;
  return removed;
}

void ChannelProtocol::open() {
  const Grains& g = sim_.grains();
  const double top = g.size() ? *std::max_element(g.y.begin(), g.y.end()) : 0.0;
  if (top >= spec_.height)
    throw std::runtime_error("channel.height: the settled bed reaches y = " + std::to_string(top) +
                             ", above the channel height H = " + std::to_string(spec_.height) +
                             "; raise the height or use fewer grains");
  // The roof and the slot at once (one force evaluation), if a caller
  // skipped settle().
  BoundaryState state = sim_.boundary_state();
  state.slot_open = true;
  sim_.set_boundaries(covered_box(), state);
  sim_.reset_clock();
  wraps_at_open_ = sim_.neighbor_search().wrap_counts()[1][0];
  mass_at_open_ = sim_.neighbor_search().wrap_masses()[1][0];
  phase_ = ChannelPhase::flowing;
}

long ChannelProtocol::discharged() const {
  return sim_.neighbor_search().wrap_counts()[1][0] - wraps_at_open_;
}

double ChannelProtocol::discharged_mass() const {
  return sim_.neighbor_search().wrap_masses()[1][0] - mass_at_open_;
}

// CHAN: u8 phase, f64 settle start, bool inserts placed, i64 wraps at open,
// f64 mass at open.
void ChannelProtocol::save_state(StateWriter& out) const {
  out.u8(static_cast<std::uint8_t>(phase_));
  out.f64(settle_start_);
  out.boolean(inserts_placed_);
  out.i64(wraps_at_open_);
  out.f64(mass_at_open_);
}

void ChannelProtocol::restore_state(StateReader& in) {
  const std::uint8_t phase = in.u8();
  if (phase > static_cast<std::uint8_t>(ChannelPhase::flowing))
    in.fail("channel phase " + std::to_string(phase) + " is not settling (0) or flowing (1)");
  phase_ = static_cast<ChannelPhase>(phase);
  settle_start_ = in.f64();
  inserts_placed_ = in.boolean();
  wraps_at_open_ = in.i64();
  mass_at_open_ = in.f64();
  in.expect_end();
}

}  // namespace granflow
