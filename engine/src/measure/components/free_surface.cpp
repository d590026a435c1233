// The free-surface component: theta per side of the feed stream, per frame.
#include "components.hpp"

namespace granflow::measure {

FreeSurfaceComponent::FreeSurfaceComponent(const Scene& scene, const FieldsComponent& fields)
    : fields_(fields), options_(FreeSurfaceOptions::for_channel(*scene.channel)) {
  const EscapeOptions stream = EscapeOptions::for_channel(*scene.channel, 0.0, 0.0);
  left_edge_ = stream.left_edge(), right_edge_ = stream.right_edge();
}

void FreeSurfaceComponent::sample(const Simulation&, Observables& out) {
  surface_ = free_surface(*fields_.last(), options_);
  for (const UnitScalar& v : scalars(surface_)) out.emplace_back(v.name, v.value);
}

void FreeSurfaceComponent::write(const Simulation&, H5mdWriter& out) {
  if (out.frames() != 1) return;
  const Attributes a = attributes();
  for (const UnitScalar& v : scalars(surface_)) {
    out.set_observable_attributes(v.name, a);
    out.set_observable_unit(v.name, v.unit);
  }
}

std::vector<UnitScalar> FreeSurfaceComponent::scalars(const FreeSurface& s) const {
  return {{"theta_left_deg", s.theta_left_deg, "deg"},
          {"theta_right_deg", s.theta_right_deg, "deg"},
          {"theta_left_se_deg", s.se_theta_left_deg, "deg"},
          {"theta_right_se_deg", s.se_theta_right_deg, "deg"},
          {"surface_left", s.left.at(left_edge_), "d_p"},
          {"surface_right", s.right.at(right_edge_), "d_p"}};
}

Attributes FreeSurfaceComponent::attributes() const {
  const FreeSurfaceOptions& o = options_;
  Attributes a;
  a.numbers = {{"threshold", o.threshold},
               {"y_min", o.y_min},
               {"wall_left", o.wall_left},
               {"wall_right", o.wall_right},
               {"wall_margin", o.wall_margin},
               {"stream_centre", o.stream_centre},
               {"stream_half_width", o.stream_half_width},
               {"left_edge", left_edge_},
               {"right_edge", right_edge_},
               // The inserts counted as bed (FreeSurfaceOptions::obstacles);
               // engines before it wrote no such attribute and read an
               // insert's room as the bed's end.
               {"obstacles", static_cast<double>(o.obstacles.size())}};
  a.texts = {{"definition",
              "free surface per bin column where the solids fraction falls below threshold "
              "(scanning up from y_min), a least-squares line per side; theta = atan(slope), "
              "positive when the surface rises towards the stream; the inserts' room counts as "
              "bed at twice the threshold; surface_left/right = the "
              "line at left_edge/right_edge (docs/measurements.md)"}};
  return a;
}

}  // namespace granflow::measure
