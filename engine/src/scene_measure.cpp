#include "scene_measure.hpp"

#include <algorithm>

#include "granflow/field_checks.hpp"
#include "granflow/measure/component.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scene_fields.hpp"

namespace granflow {

using field_checks::check;
using field_checks::finite;
using field_checks::num;
using field_checks::positive;

void validate_measure(const Scene& scene) {
  if (!scene.measure) return;
  check(scene.channel.has_value(), "measure",
        "the measurements are those of a channel's flow: give a channel or remove measure");
  const MeasureSpec& m = *scene.measure;
  const ChannelSpec& c = *scene.channel;
  if (m.fields) {
    check_fields(*m.fields, kMeasureFieldsFields, "measure.fields");
    const double bin = m.fields->bin_size;
    const double bins = measure::channel_bin_count(c.width, c.height, bin);
    check(bins <= kMaxBins, "measure.fields.bin_size",
          num(bin) + " makes " + num(bins) + " bins of the channel's " + num(c.width) + " x " +
              num(c.height) + "; at most " + num(kMaxBins));
  }
  // Each measurement's inputs, from the registry.
  const std::vector<std::string> names = measure::asked(m);
  for (const measure::MeasurementInfo& r : measure::registry()) {
    const auto has = [&](const char* n) {
      return std::find(names.begin(), names.end(), n) != names.end();
    };
    if (r.needs && has(r.name))
      check(has(r.needs), std::string("measure.") + r.name,
            std::string("needs measure.") + r.needs + " too (" + r.why + ")");
  }
  if (m.averages) {
    check_fields(*m.averages, kMeasureAveragesFields, "measure.averages");
    const double w = m.averages->window;
    check(w >= scene.run.output_interval, "measure.averages.window",
          num(w) + " is shorter than run.output_interval " + num(scene.run.output_interval) +
              ": a window would hold no frame");
  }
  if (m.exit) {
    check_fields(*m.exit, kMeasureExitFields, "measure.exit");
    const measure::Region r = measure::exit_region(scene);
    check(r.x0 < r.x1, "measure.exit",
          "x0 " + num(r.x0) + " must be < x1 " + num(r.x1) +
              " (an absent bound is the default region's)");
    check(r.y0 < r.y1, "measure.exit",
          "y0 " + num(r.y0) + " must be < y1 " + num(r.y1) +
              " (an absent bound is the default region's)");
  }
}

}  // namespace granflow
