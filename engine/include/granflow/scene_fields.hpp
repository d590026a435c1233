// The scene's number fields, declared once: each row names the proto field
// (scene.proto), the struct member it fills (whose initializer in scene.hpp
// is the one default), the bound validate() holds it to, its unit and its
// line of docs. The scene converter (granflow_scenefile) reads a section
// through its table, validate() checks each row's bound naming the field's
// path, and docs/scene-fields.md is the table printed (`granflow-engine
// fields`; a test keeps the two equal). Checks across fields (a slot
// narrower than the channel, frames no closer than a step) stay in scene.cpp.
// The contact laws have tables of their own (contact/law_fields.hpp).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <type_traits>
#include <variant>

#include "granflow/scene.hpp"
#include "granflow/units.hpp"

namespace granflow {

enum class Bound {
  finite,        // a finite number
  positive,      // > 0
  non_negative,  // >= 0
  fraction,      // in (0, 1]
  above_one,     // > 1
  count,         // an integer >= 0
};

// What a bound says, for messages and docs: "> 0", "in (0, 1]".
const char* bound_text(Bound b);

template <class Spec>
struct SceneField {
  const char* name;  // the proto field's name, and the last part of its path
  std::variant<double Spec::*, std::optional<double> Spec::*, std::int64_t Spec::*, int Spec::*,
               std::uint64_t Spec::*>
      member;
  Bound bound;
  const char* unit;  // reduced units (units.hpp); "1" for a number without one
  const char* doc;   // what it is, one line
  const char* why = "";  // said after the bound in an error, e.g. "(0: never sort)"
};

inline constexpr std::array<SceneField<RunSpec>, 7> kRunFields{{
    {"time_step", &RunSpec::time_step, Bound::positive, units::kTime, "the time step dt"},
    {"duration", &RunSpec::duration, Bound::non_negative, units::kTime,
     "simulated time (of the flow, for a channel)"},
    {"output_interval", &RunSpec::output_interval, Bound::positive, units::kTime,
     "time between frames, at least time_step"},
    {"skin", &RunSpec::skin, Bound::positive, units::kOne,
     "Verlet skin as a fraction of the largest grain diameter"},
    {"time_step_fraction", &RunSpec::time_step_fraction, Bound::fraction, units::kOne,
     "the guard refuses time_step above this times the shortest stability time scale"},
    {"guard_impact_speed", &RunSpec::guard_impact_speed, Bound::positive, units::kVelocity,
     "impact speed at which the guard evaluates speed-dependent (Hertz) contact durations"},
    {"sort_every_rebuilds", &RunSpec::sort_every_rebuilds, Bound::count, units::kOne,
     "spatial sort of the grains every this many neighbour-list rebuilds", "(0: never sort)"},
}};

inline constexpr std::array<SceneField<HealthSpec>, 3> kHealthFields{{
    {"check_interval", &HealthSpec::check_interval, Bound::count, units::kOne,
     "steps between health checks", "(steps between checks; 0: never)"},
    {"max_overlap", &HealthSpec::max_overlap, Bound::fraction, units::kOne,
     "largest overlap allowed, as a fraction of the pair's smaller diameter",
     "(a fraction of the smaller diameter)"},
    {"energy_growth", &HealthSpec::energy_growth, Bound::above_one, units::kOne,
     "the factor by which the mechanical energy may grow without input",
     "(the factor by which the mechanical energy may grow without input)"},
}};

inline constexpr std::array<SceneField<ChannelSpec>, 11> kChannelFields{{
    {"width", &ChannelSpec::width, Bound::positive, units::kLength, "2W, between the walls"},
    {"height", &ChannelSpec::height, Bound::positive, units::kLength,
     "H, periodic during the flow"},
    {"depth", &ChannelSpec::depth, Bound::positive, units::kLength,
     "B, periodic; above 2 x the largest diameter x (1 + run.skin)"},
    {"slot_width", &ChannelSpec::slot_width, Bound::positive, units::kLength,
     "d_E, the exit slot centred at x = W; below width"},
    {"coating_diameter", &ChannelSpec::coating_diameter, Bound::positive, units::kLength,
     "the inserts' coating spheres, below every insert's diameter"},
    {"removal_margin", &ChannelSpec::removal_margin, Bound::non_negative, units::kLength,
     "grains with centres within D/2 + this of an insert axis are removed"},
    {"fill_height", &ChannelSpec::fill_height, Bound::non_negative, units::kLength,
     "height of the fill region; 0: chosen for a solids fraction of 0.25 there"},
    {"seed", &ChannelSpec::seed, Bound::count, units::kOne,
     "random seed of the fill: same seed, same grains"},
    {"settle_kinetic_energy", &ChannelSpec::settle_kinetic_energy, Bound::positive, units::kOne,
     "settled below this mean kinetic energy per grain, in m g d_p of the largest species"},
    {"settle_max_time", &ChannelSpec::settle_max_time, Bound::positive, units::kTime,
     "settling not done by this time is an error"},
    {"settle_check_interval", &ChannelSpec::settle_check_interval, Bound::positive, units::kTime,
     "time between checks of the settling criterion"},
}};

inline constexpr std::array<SceneField<Insert>, 3> kInsertFields{{
    {"x", &Insert::x, Bound::finite, units::kLength, "axis position across the channel"},
    {"height", &Insert::height, Bound::finite, units::kLength,
     "L, the axis height above the bottom plate"},
    {"diameter", &Insert::diameter, Bound::finite, units::kLength,
     "D, the outer diameter of the coated insert; above channel.coating_diameter"},
}};

inline constexpr std::array<SceneField<MeasureSpec::Fields>, 1> kMeasureFieldsFields{{
    {"bin_size", &MeasureSpec::Fields::bin_size, Bound::positive, units::kLength,
     "square bins of this side in x-y"},
}};

inline constexpr std::array<SceneField<MeasureSpec::Averages>, 1> kMeasureAveragesFields{{
    {"window", &MeasureSpec::Averages::window, Bound::positive, units::kTime,
     "window length, at least run.output_interval"},
}};

inline constexpr std::array<SceneField<MeasureSpec::Exit>, 4> kMeasureExitFields{{
    {"x0", &MeasureSpec::Exit::x0, Bound::finite, units::kLength,
     "the exit region's left edge; absent: W - d_E / 2"},
    {"x1", &MeasureSpec::Exit::x1, Bound::finite, units::kLength,
     "its right edge; absent: W + d_E / 2"},
    {"y0", &MeasureSpec::Exit::y0, Bound::finite, units::kLength, "its bottom; absent: 0"},
    {"y1", &MeasureSpec::Exit::y1, Bound::finite, units::kLength, "its top; absent: d_E"},
}};

// Checks `v` against `b`, naming `field`; throws SceneError.
void check_bound(double v, Bound b, const std::string& field, const char* why);
void check_bound(std::int64_t v, Bound b, const std::string& field, const char* why);

// Checks each row's bound on `spec`, naming `prefix` + "." + the row's name
// (an absent optional passes); throws SceneError for the first that fails.
template <class Spec, std::size_t N>
void check_fields(const Spec& spec, const std::array<SceneField<Spec>, N>& fields,
                  const std::string& prefix) {
  for (const SceneField<Spec>& f : fields) {
    const std::string path = prefix + "." + f.name;
    std::visit(
        [&](auto member) {
          const auto& v = spec.*member;
          using T = std::decay_t<decltype(v)>;
          if constexpr (std::is_same_v<T, std::optional<double>>) {
            if (v) check_bound(*v, f.bound, path, f.why);
          } else if constexpr (std::is_same_v<T, double>) {
            check_bound(v, f.bound, path, f.why);
          } else if constexpr (std::is_same_v<T, std::uint64_t>) {
            // every value is one (a seed)
          } else {
            check_bound(static_cast<std::int64_t>(v), f.bound, path, f.why);
          }
        },
        f.member);
  }
}

// The markdown of docs/scene-fields.md: one table per section, each row's
// path, default (from the struct), bound, unit and doc.
std::string scene_fields_markdown();

}  // namespace granflow
