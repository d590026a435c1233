// Measurements: the components a channel scene's measure section asks for
// (granflow/measure/component.hpp), built once, called in a fixed order, timed,
// and checkpointed under their names.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <limits>
#include <stdexcept>
#include <string>

#include "components.hpp"

namespace granflow::measure {
namespace {

// Large and small by diameter; a scene whose species all have one diameter has
// neither (every species "other": fractions and the exit composition are NaN).
SpeciesClasses size_classes(const Scene& scene) {
  try {
    return SpeciesClasses::by_diameter(scene.species);
  } catch (const std::invalid_argument&) {
    spdlog::warn(
        "all species have one diameter: no large and small grains, so the number "
        "fractions and the exit composition are NaN");
    return {std::vector<SizeClass>(scene.species.size(), SizeClass::other)};
  }
}

}  // namespace

Measurements::Measurements(const Scene& scene, const Box& box) {
  if (!scene.channel) throw std::logic_error("Measurements: a channel scene's");
  const MeasureSpec m = scene.measure.value_or(MeasureSpec{});
  const SpeciesClasses classes =
      m.exit || m.fields ? size_classes(scene) : SpeciesClasses{{}};
  auto add = [this](std::unique_ptr<Component> c) -> Component& {
    entries_.push_back({std::move(c), 0.0});
    return *entries_.back().component;
  };
  // validate() has checked that each one's inputs are measured too.
  if (m.bed) add(std::make_unique<BedComponent>());
  if (m.exit) add(std::make_unique<ExitComponent>(scene, classes));
  if (m.fields) fields_ = &static_cast<FieldsComponent&>(add(std::make_unique<FieldsComponent>(scene, box, classes)));
  const FreeSurfaceComponent* surface = nullptr;
  if (m.free_surface)
    surface = &static_cast<FreeSurfaceComponent&>(
        add(std::make_unique<FreeSurfaceComponent>(scene, *fields_)));
  if (m.escapes) add(std::make_unique<EscapesComponent>(scene, box, *surface));
  if (m.averages) add(std::make_unique<AveragesComponent>(scene, *fields_, surface));
  std::string names;
  for (const Entry& e : entries_) names += (names.empty() ? "" : ", ") + std::string(e.component->name());
  spdlog::info("measurements: {}", names.empty() ? "none" : names);
}

Measurements::~Measurements() = default;

template <class Call>
void Measurements::each(Call&& call) {
  for (Entry& e : entries_) timed(e, [&] { call(*e.component); });
}

template <class Call>
void Measurements::timed(Entry& e, Call&& call) {
  const auto t = std::chrono::steady_clock::now();
  call();
  e.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

// Every flow step: only the components due are called (and timed).
void Measurements::track(const Simulation& sim, std::int64_t flow_step) {
  for (Entry& e : entries_) {
    const std::int64_t every = e.component->track_steps();
    if (every > 0 && flow_step % every == 0) timed(e, [&] { e.component->track(sim); });
  }
}

std::int64_t Measurements::steps_to_next_track(std::int64_t flow_step) const {
  std::int64_t n = std::numeric_limits<std::int64_t>::max();
  for (const Entry& e : entries_)
    if (const std::int64_t every = e.component->track_steps(); every > 0)
      n = std::min(n, every - flow_step % every);
  return n;
}

void Measurements::prime(const Simulation& sim) {
  for (Entry& e : entries_)
    if (e.component->track_steps() > 0) timed(e, [&] { e.component->track(sim); });
}

void Measurements::sample(const Simulation& sim, Observables& out) {
  each([&](Component& c) { c.sample(sim, out); });
}

void Measurements::write(const Simulation& sim, H5mdWriter& out) {
  each([&](Component& c) { c.write(sim, out); });
}

void Measurements::finish(H5mdWriter& out) {
  each([&](Component& c) { c.finish(out); });
}

const FieldSample* Measurements::last_sample() const { return fields_ ? fields_->last() : nullptr; }

void Measurements::save_state(StateWriter& out) const {
  out.u64(entries_.size());
  for (const Entry& e : entries_) {
    StateWriter w;
    e.component->save_state(w);
    out.str(e.component->name());
    out.str(w.bytes());
  }
}

void Measurements::restore_state(StateReader& in) {
  std::string ours, saved;
  for (const Entry& e : entries_) ours += (ours.empty() ? "" : ", ") + std::string(e.component->name());
  const std::uint64_t n = in.u64();
  if (n != entries_.size())
    in.fail(std::to_string(n) + " measurements, this scene has " +
            std::to_string(entries_.size()) + " (" + ours + ")");
  for (Entry& e : entries_) {
    const std::string name = in.str();
    if (name != e.component->name())
      in.fail("measurement '" + name + "' where this scene has '" + e.component->name() +
              "' (its measurements: " + ours + ")");
    const std::string bytes = in.str();
    StateReader r(bytes, in.what() + ", " + name);
    e.component->restore_state(r);
    r.expect_end();
  }
  in.expect_end();
}

std::vector<std::pair<std::string, double>> Measurements::seconds() const {
  std::vector<std::pair<std::string, double>> out;
  for (const Entry& e : entries_) out.emplace_back(e.component->name(), e.seconds);
  return out;
}

}  // namespace granflow::measure
