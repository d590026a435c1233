// The protocol of the paper's channel scene: fill with the slot closed,
// close the roof once the fill has come down below H (the height becomes
// periodic, the closed plate is floor and roof), settle, place the inserts,
// open the slot, flow. Its geometry: channel_geometry.hpp; the bed's
// measures: measure/bed.hpp.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/simulation.hpp"
#include "granflow/state_io.hpp"

namespace granflow {

struct SettleReport {
  double time = 0.0;                // settling time [sqrt(d_p/g)]
  double kinetic_per_grain = 0.0;   // mean kinetic energy per grain at the end
  double threshold = 0.0;           // the criterion, absolute
  double bed_height = 0.0;          // settled bed height [d_p]
  std::size_t grains = 0;
  bool covered = false;             // the roof is closed (see ChannelProtocol::settle_check)
  // What the check does (ChannelProtocol::assess): closes the roof, finds
  // the bed settled, or throws (settle_max_time passed).
  bool cover_due = false, settled = false, timed_out = false;
};

// The unit of the settling criterion and of kinetic energy per grain in
// reports: m g d_p of a grain of the largest species (m from its diameter and
// density, g = |gravity|).
double settle_energy_unit(const Scene& scene);

enum class ChannelPhase : std::uint8_t {
  settling,  // slot closed, until settled (the roof closes on the way)
  flowing,   // after open(): height periodic, slot open
};

class ChannelProtocol {
 public:
  // sim must hold a channel scene, freshly assembled (the fill phase), or
  // one restored from a checkpoint (then restore_state() follows).
  explicit ChannelProtocol(Simulation& sim);

  // Advances until the roof is closed and the mean kinetic energy per grain
  // falls below the scene's threshold, checking every settle_check_interval;
  // `progress` is called at each check.
  // Throws std::runtime_error if settle_max_time passes first.
  SettleReport settle(const std::function<void(const Simulation&, double)>& progress = {});

  // settle() in pieces, for a caller that steps the simulation itself (to
  // stop, report or checkpoint between steps): the steps between checks,
  // and one check of the criterion at the current state, counting the time
  // from the protocol's construction (or its restored start).
  //
  // The fill starts in a box taller than H where it must. At the first check
  // at which every grain is below H less one diameter, the check closes the
  // roof: the box takes the height H, periodic, as in the flow, so that the
  // closed plate is also the roof (the plate of the channel above, in the
  // picture of a series of channels). From then on no grain can rise above
  // H: grains splashed up by the last of the fill bounce off the roof instead
  // of flying for tens of d_p and holding the settling open (small grains,
  // with restitution 0.96-0.97 in the paper's contact model, take hundreds of
  // time units to stop bouncing on a free bed), and the box need not change
  // again when the slot opens.
  //
  // True when settled: the roof is closed and the mean kinetic energy per
  // grain is below the threshold. `report` gets the kinetic energy per grain,
  // the threshold, whether the roof is closed and, when settled, the time and
  // bed height. Throws std::runtime_error when settle_max_time has passed
  // unsettled.
  std::int64_t settle_check_steps() const;
  bool settle_check(SettleReport& report);
  // What settle_check() would find and do at the current state, changing
  // nothing (bed_height only when settled with the roof closed already):
  // over MPI ranks the driver asks it of rank 0's gathered mirror, and only
  // when the check would change the world does every rank run it.
  SettleReport assess() const;
  // What settle_check() does with what assess() found: closes the roof when
  // due (the bed height then taken in the covered box's grain order, where
  // settled), throws when timed out, returns whether settled. Over ranks the
  // other ranks apply rank 0's report to their world, which holds no grain
  // meanwhile.
  bool apply(SettleReport& report);
  // The roof is closed: the box has the height H, periodic.
  bool covered() const;
  // Places the inserts: removes grains within D/2 + removal_margin of each
  // axis and adds the coating spheres (the layout's inserts body). Returns
  // how many grains were removed.
  std::size_t place_inserts();
  // Opens the slot (closing the roof first if a caller skipped settle())
  // and restarts the clock at 0. Throws if the bed reaches above H.
  void open();
  // Grains (count, mass) that have left through the slot since open().
  long discharged() const;
  double discharged_mass() const;

  ChannelPhase phase() const { return phase_; }
  bool inserts_placed() const { return inserts_placed_; }

  // Checkpoints (the CHAN section): phase, settling start, inserts placed,
  // the wrap counts at open. The Simulation is saved on its own.
  void save_state(StateWriter& out) const;
  void restore_state(StateReader& in);

 private:
  Box covered_box() const;  // the layout's box with the roof closed: height H, periodic
  void cover();

  Simulation& sim_;
  const ChannelSpec spec_;
  ChannelPhase phase_ = ChannelPhase::settling;
  double settle_start_ = 0.0;  // sim time when settling began
  bool inserts_placed_ = false;
  long wraps_at_open_ = 0;
  double mass_at_open_ = 0.0;
};

}  // namespace granflow
