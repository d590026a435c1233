// The scene's field tables (scene_fields.hpp): bounds and the docs table.
#include "granflow/scene_fields.hpp"

#include <fmt/format.h>

#include <cmath>

#include "granflow/field_checks.hpp"

namespace granflow {

using field_checks::check;
using field_checks::finite;
using field_checks::num;

const char* bound_text(Bound b) {
  switch (b) {
    case Bound::finite:
      return "finite";
    case Bound::positive:
      return "> 0";
    case Bound::non_negative:
      return ">= 0";
    case Bound::fraction:
      return "in (0, 1]";
    case Bound::above_one:
      return "> 1";
    case Bound::count:
      return "an integer >= 0";
  }
  return "";
}

void check_bound(double v, Bound b, const std::string& field, const char* why) {
  finite(v, field);
  const std::string tail = why && *why ? std::string(" ") + why : std::string();
  switch (b) {
    case Bound::finite:
      return;
    case Bound::positive:
      return check(v > 0.0, field, num(v) + " must be > 0" + tail);
    case Bound::non_negative:
      return check(v >= 0.0, field, num(v) + " must be >= 0" + tail);
    case Bound::fraction:
      return check(v > 0.0 && v <= 1.0, field, num(v) + " must be in (0, 1]" + tail);
    case Bound::above_one:
      return check(v > 1.0, field, num(v) + " must be > 1" + tail);
    case Bound::count:
      return check(v >= 0.0 && v == std::floor(v), field,
                   num(v) + " must be an integer >= 0" + tail);
  }
}

void check_bound(std::int64_t v, Bound b, const std::string& field, const char* why) {
  const std::string tail = why && *why ? std::string(" ") + why : std::string();
  switch (b) {
    case Bound::count:
    case Bound::non_negative:
      return check(v >= 0, field, std::to_string(v) + " must be >= 0" + tail);
    case Bound::positive:
      return check(v > 0, field, std::to_string(v) + " must be > 0" + tail);
    default:
      return check_bound(static_cast<double>(v), b, field, why);
  }
}

namespace {

// GCC 12 warns of reading an optional through a member pointer of a section
// that has none (-Warray-bounds, -Wmaybe-uninitialized) on branches the
// table's constant alternatives never take.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Warray-bounds"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
template <class Spec, std::size_t N>
void table(std::string& out, const std::string& path,
           const std::array<SceneField<Spec>, N>& fields) {
  const Spec defaults{};
  out += fmt::format(
      "\n### `{}`\n\n| field | default | bound | unit | what |\n|---|---|---|---|---|\n", path);
  for (const SceneField<Spec>& f : fields) {
    std::string value;
    if (const auto* d = std::get_if<double Spec::*>(&f.member)) {
      value = num(defaults.**d);
    } else if (const auto* o = std::get_if<std::optional<double> Spec::*>(&f.member)) {
      const std::optional<double>& v = defaults.**o;
      value = v.has_value() ? num(*v) : "absent";
    } else if (const auto* i = std::get_if<std::int64_t Spec::*>(&f.member)) {
      value = std::to_string(defaults.**i);
    } else if (const auto* n = std::get_if<int Spec::*>(&f.member)) {
      value = std::to_string(defaults.**n);
    } else if (const auto* u = std::get_if<std::uint64_t Spec::*>(&f.member)) {
      value = std::to_string(defaults.**u);
    }
    out += fmt::format("| `{}.{}` | {} | {} | {} | {} |\n", path, f.name, value,
                       bound_text(f.bound), f.unit, f.doc);
  }
}
#pragma GCC diagnostic pop

}  // namespace

std::string scene_fields_markdown() {
  std::string out =
      "# Scene fields\n\n"
      "Every number field of a scene's `run`, `channel` and `measure` sections: its default\n"
      "(what an absent field takes), the bound a submit is refused outside of (the error names\n"
      "the field's path), its unit and what it is. Generated from the engine's field tables\n"
      "(`engine/include/granflow/scene_fields.hpp`) by `granflow-engine fields`; a test keeps\n"
      "this file equal to that output. Checks across fields (a slot narrower than the channel,\n"
      "inserts inside it and apart, frames no closer than a step, bins and steps within the\n"
      "server's limits) are in `engine/src/scene.cpp` and `scene_measure.cpp`; the contact\n"
      "laws' parameters in docs/physics.md.\n";
  table(out, "run", kRunFields);
  table(out, "run.health", kHealthFields);
  table(out, "channel", kChannelFields);
  table(out, "channel.inserts[i]", kInsertFields);
  table(out, "measure.fields", kMeasureFieldsFields);
  table(out, "measure.averages", kMeasureAveragesFields);
  table(out, "measure.exit", kMeasureExitFields);
  return out;
}

}  // namespace granflow
