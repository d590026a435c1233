// A static body kind: the channel's bottom plate with its exit slot, the body
// "plate".
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "granflow/contact/static_bodies.hpp"
#include "granflow/state_io.hpp"

namespace granflow {

class SlotPlate;

// A sheet of zero thickness in the plane y = y, spanning x in [x_lo, x_hi]
// and all z, with the slot (slot_centre -+ slot_width / 2) cut out while the
// boundary state has it open.
struct SlotPlateBody {
  using Geometry = SlotPlate;
  static constexpr const char* kind = "slot_plate";
  double y = 0.0;
  double x_lo = 0.0, x_hi = 1.0;
  double slot_centre = 0.5, slot_width = 0.0;

  std::vector<std::string> names() const { return {"plate"}; }
  // The guard's contact: a grain of radius r on the plate's face, r_eff = r
  // (on the slot's rim, a straight edge, r_eff = r too).
  double guard_radius(double r) const { return r; }
  void save(StateWriter& out) const {
    out.f64(y), out.f64(x_lo), out.f64(x_hi), out.f64(slot_centre), out.f64(slot_width);
  }
  static SlotPlateBody restore(StateReader& in) {
    SlotPlateBody b;
    b.y = in.f64(), b.x_lo = in.f64(), b.x_hi = in.f64();
    b.slot_centre = in.f64(), b.slot_width = in.f64();
    return b;
  }
};

// The geometry. A grain meets the closest point of the plate: on a face
// (normal +-y) or, beside the slot, on the rim, a straight edge along z
// (normal from the edge towards the grain centre). When y is periodic the
// plate is also the roof of the channel below (the grain's y distance is
// taken by the minimum image), as in a series of channels.
class SlotPlate {
 public:
  static constexpr const char* name = "grain-plate";
  SlotPlate(double y0, double x_lo, double x_hi, double slot_centre, double slot_width)
      : y0_(y0), x_lo_(x_lo), x_hi_(x_hi), centre_(slot_centre), half_(0.5 * slot_width) {
    set_open(false);
  }
  SlotPlate(const SlotPlateBody& b, const Box&, double)
      : SlotPlate(b.y, b.x_lo, b.x_hi, b.slot_centre, b.slot_width) {}

  void reconfigure(const Box& box, const BoundaryState& state) {
    periodic_y_ = box.periodic[1];
    height_ = box.length().y();
    set_open(state.slot_open);
  }
  bool open() const { return segments_ == 2; }

  void candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                  std::vector<std::int32_t>& grain, std::vector<std::int32_t>& feature) const {
    for (std::size_t i = begin; i < end; ++i)
      if (std::abs(dy(g.y[i])) < g.radius[i] + skin) {
        grain.push_back(static_cast<std::int32_t>(i));
        feature.push_back(0);
      }
  }

  bool touch(const Grains& g, std::size_t i, std::int32_t, Touch& t) const {
    const double r = g.radius[i];
    const double ey = dy(g.y[i]);
    if (std::abs(ey) >= r) return false;
    // Closest point of the plate: the nearest of its one or two segments.
    double best = std::numeric_limits<double>::infinity(), ex_best = 0.0;
    for (int s = 0; s < segments_; ++s) {
      const double ex = g.x[i] - std::clamp(g.x[i], lo_[s], hi_[s]);
      if (ex * ex < best) best = ex * ex, ex_best = ex;
    }
    const double d2 = best + ey * ey;
    if (d2 >= r * r) return false;
    const double d = std::sqrt(d2);
    // A centre exactly on the sheet is pushed up, back into the channel.
    t.n = d > 0.0 ? Vec3(ex_best / d, ey / d, 0.0) : Vec3(0.0, 1.0, 0.0);
    t.delta = r - d;
    t.r_eff = r;
    t.size = 2.0 * r;
    return true;
  }
  std::int64_t key(std::int32_t) const { return 0; }
  std::vector<std::string> bodies() const { return {"plate"}; }
  std::int32_t body(std::int32_t) const { return 0; }

 private:
  double dy(double y) const {
    double e = y - y0_;
    if (periodic_y_) e -= height_ * std::round(e / height_);
    return e;
  }
  void set_open(bool open) {
    if (open) {
      segments_ = 2;
      lo_ = {x_lo_, centre_ + half_};
      hi_ = {centre_ - half_, x_hi_};
    } else {
      segments_ = 1;
      lo_ = {x_lo_, x_lo_};
      hi_ = {x_hi_, x_hi_};
    }
  }

  double y0_, x_lo_, x_hi_, centre_, half_;
  bool periodic_y_ = false;
  double height_ = 0.0;
  int segments_ = 1;
  std::array<double, 2> lo_{}, hi_{};
};

}  // namespace granflow
