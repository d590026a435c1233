// Measurements: the components a channel scene's measure section asks for
// (granflow/measure/component.hpp), built once, called in a fixed order, timed,
// and checkpointed under their names.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>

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

// What a row's make() is given: the scene, the flow's box, the size classes
// and the components built before it (those it uses come first in kRows).
struct Built {
  const Scene& scene;
  const Box& box;
  const SpeciesClasses& classes;
  const std::vector<std::unique_ptr<Component>>& before;

  template <class T>
  const T* find(std::string_view name) const {
    for (const auto& c : before)
      if (c->name() == name) return &dynamic_cast<const T&>(*c);
    return nullptr;
  }
  template <class T>
  const T& get(std::string_view name) const {
    const T* c = find<T>(name);
    if (!c) throw std::logic_error("measurement " + std::string(name) + " is needed but not built");
    return *c;
  }
};

struct Row {
  MeasurementInfo info;
  bool (*asked)(const MeasureSpec&);
  std::unique_ptr<Component> (*make)(const Built&);
};

// The registry: a measurement is its file in this folder and its row here.
// Built and called in this order.
const Row kRows[] = {
    {{"bed", "bed_height and bulk_solids_fraction per frame", nullptr, nullptr},
     [](const MeasureSpec& m) { return m.bed; },
     [](const Built&) -> std::unique_ptr<Component> { return std::make_unique<BedComponent>(); }},
    {{"exit", "the exit region's n_l, n_s and n_l - n_s per frame; the fit of n_l - n_s at the end",
      nullptr, nullptr},
     [](const MeasureSpec& m) { return m.exit.has_value(); },
     [](const Built& b) -> std::unique_ptr<Component> {
       return std::make_unique<ExitComponent>(b.scene, b.classes);
     }},
    {{"fields", "the binned fields of every frame (/fields)", nullptr, nullptr},
     [](const MeasureSpec& m) { return m.fields.has_value(); },
     [](const Built& b) -> std::unique_ptr<Component> {
       return std::make_unique<FieldsComponent>(b.scene, b.box, b.classes);
     }},
    {{"free_surface", "theta per side of the feed stream, per frame", "fields",
      "it is found in their solids fraction"},
     [](const MeasureSpec& m) { return m.free_surface; },
     [](const Built& b) -> std::unique_ptr<Component> {
       return std::make_unique<FreeSurfaceComponent>(b.scene,
                                                     b.get<FieldsComponent>("fields"));
     }},
    {{"escapes", "the grains leaving the feed stream above the free surface (/escapes)",
      "free_surface", "escapes are counted above it"},
     [](const MeasureSpec& m) { return m.escapes; },
     [](const Built& b) -> std::unique_ptr<Component> {
       return std::make_unique<EscapesComponent>(
           b.scene, b.box, b.get<FreeSurfaceComponent>("free_surface"));
     }},
    {{"averages", "the fields averaged over windows (/fields_average)", "fields",
      "it averages them"},
     [](const MeasureSpec& m) { return m.averages.has_value(); },
     [](const Built& b) -> std::unique_ptr<Component> {
       return std::make_unique<AveragesComponent>(b.scene, b.get<FieldsComponent>("fields"),
                                                  b.find<FreeSurfaceComponent>("free_surface"),
                                                  b.box);
     }},
    {{"coordination",
      "coordination_number (Z = 2 C / N) and body_contacts_per_grain per frame; not in the paper, "
      "so only when asked for",
      nullptr, nullptr},
     [](const MeasureSpec& m) { return m.coordination; },
     [](const Built&) -> std::unique_ptr<Component> {
       return std::make_unique<CoordinationComponent>();
     }},
};

}  // namespace

std::vector<MeasurementInfo> registry() {
  std::vector<MeasurementInfo> out;
  for (const Row& r : kRows) out.push_back(r.info);
  return out;
}

std::vector<std::string> asked(const MeasureSpec& m) {
  std::vector<std::string> out;
  for (const Row& r : kRows)
    if (r.asked(m)) out.emplace_back(r.info.name);
  return out;
}

Measurements::Measurements(const Scene& scene, const Box& box) {
  if (!scene.channel) throw std::logic_error("Measurements: a channel scene's");
  const MeasureSpec m = scene.measure.value_or(MeasureSpec{});
  const SpeciesClasses classes =
      m.exit || m.fields ? size_classes(scene) : SpeciesClasses{{}};
  std::vector<std::unique_ptr<Component>> built;
  // validate() has checked that each one's inputs are measured too.
  for (const Row& r : kRows) {
    if (!r.asked(m)) continue;
    built.push_back(r.make(Built{scene, box, classes, built}));
    if (built.back()->name() != std::string_view(r.info.name))
      throw std::logic_error(std::string("measurement row ") + r.info.name + " made " +
                             built.back()->name());
  }
  for (auto& c : built) {
    if (c->name() == std::string_view("fields")) fields_ = &static_cast<const FieldsComponent&>(*c);
    entries_.push_back({std::move(c), 0.0});
  }
  std::string names;
  for (const Entry& e : entries_)
    names += (names.empty() ? "" : ", ") + std::string(e.component->name());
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

void Measurements::open(H5mdWriter& out) {
  each([&](Component& c) { c.open(out); });
}

void Measurements::write(const Simulation& sim, H5mdWriter& out) {
  each([&](Component& c) {
    c.write(sim, out);
    out.flush();
  });
}

void Measurements::finish(H5mdWriter& out) {
  each([&](Component& c) {
    c.finish(out);
    out.flush();
  });
}

const FieldSample* Measurements::last_sample() const { return fields_ ? fields_->last() : nullptr; }

std::int64_t Measurements::field_frames() const { return fields_ ? fields_->frames() : 0; }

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
  for (const Entry& e : entries_)
    ours += (ours.empty() ? "" : ", ") + std::string(e.component->name());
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
