// The fields component: the binned fields of every frame.
#include <spdlog/spdlog.h>

#include <stdexcept>

#include "components.hpp"

namespace granflow::measure {
namespace {

// Bins of the asked size over the box; stretched (and said so) when the box is
// not a whole number of them.
BinGrid bin_grid(const Box& box, double size) {
  try {
    return make_bin_grid(box, size, BinFit::exact);
  } catch (const std::invalid_argument&) {
    const BinGrid g = make_bin_grid(box, size, BinFit::stretch);
    spdlog::warn("bin size {:.4g} does not divide the box {:.4g} x {:.4g}: bins of {:.4g} x {:.4g}",
                 size, box.length().x(), box.length().y(), g.dx(), g.dy());
    return g;
  }
}

double bin_size(const Scene& scene) {
  return scene.measure ? scene.measure->fields.value().bin_size : MeasureSpec::Fields{}.bin_size;
}

}  // namespace

FieldsComponent::FieldsComponent(const Scene& scene, const Box& box, const SpeciesClasses& classes)
    : sampler_(bin_grid(box, bin_size(scene)), classes, box.length().z()) {
  const BinGrid& g = sampler_.grid();
  spdlog::info("fields: {} x {} bins of {:.4g} x {:.4g}", g.nx, g.ny, g.dx(), g.dy());
}

void FieldsComponent::sample(const Simulation& sim, Observables&) {
  sample_ = &sampler_.sample(sim.grains(), sim.time());
}

void FieldsComponent::write(const Simulation& sim, H5mdWriter& out) {
  out.write_fields(sim.step_index(), sim.time(), *sample_);
}

}  // namespace granflow::measure
