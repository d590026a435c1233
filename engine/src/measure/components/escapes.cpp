// The escapes measurement: grains leaving the feed stream above the free
// surface, rows of /escapes (measure/output.hpp has the layout).
//
// The tracker is called every Measurements::kEscapeSteps = 10 steps. It sees
// positions only at its calls (free_surface.hpp, "Sampling"): a grain that
// crosses an edge and comes back in between is missed, and vx is taken at the
// call after the crossing. The time-step guard keeps dt <= 0.1 t_c of the
// stiffest contact (its default fraction), so 10 steps are at most one
// contact duration: a grain in the dilute layer above the surface has had at
// most about one collision between crossing and being seen, and at |vx| ~ 1
// sqrt(g d_p) it moves 10 dt |vx| ~ 1e-3 d_p (the paper's dt = 1e-4), far
// less than the stream width, so a missed there-and-back is one that turned
// within about 1e-3 d_p of the edge. The cost, one O(N) pass per 10 steps, is
// small beside 10 force passes.
#include <spdlog/spdlog.h>

#include <cmath>
#include <string>

#include "components.hpp"
#include "granflow/measure/stair_model.hpp"
#include "granflow/units.hpp"

namespace granflow::measure {
namespace {

const std::vector<Column>& escape_columns() {
  static const std::vector<Column> columns{{"time", ColumnType::f64, {}, units::kTime},
                                           {"id", ColumnType::i64, {}, ""},
                                           {"species", ColumnType::i32, {}, ""},
                                           {"edge", ColumnType::i8, {}, ""},
                                           {"x", ColumnType::f64, {}, units::kLength},
                                           {"y", ColumnType::f64, {}, units::kLength},
                                           {"vx", ColumnType::f64, {}, units::kVelocity},
                                           {"surface", ColumnType::f64, {}, units::kLength}};
  return columns;
}

}  // namespace

void EscapesOutput::open(H5mdWriter& out) {
  if (!out.exists("/escapes")) return;
  rows_ = out.open_rows("/escapes", escape_columns());
  count_ = out.row_count(*rows_);
}

void EscapesOutput::create(H5mdWriter& out, const EscapeTable& table) {
  if (rows_) throw std::logic_error(out.path() + ": /escapes exists already");
  const std::size_t n = table.species_names.size();
  if (table.species_diameters.size() != n || table.critical_speeds.size() != n)
    throw std::invalid_argument(out.path() +
                                ": /escapes: species names, diameters and critical speeds "
                                "differ in number");
  Attributes species;
  species.text_arrays = {{"species_names", table.species_names}};
  Attributes rest = table.attributes;
  rest.arrays.insert(rest.arrays.begin(), {{"species_diameters", table.species_diameters},
                                           {"critical_speeds", table.critical_speeds}});
  rest.text_arrays.insert(rest.text_arrays.begin(), {"edge_names", {"left", "right"}});
  out.create_group("/escapes", species);
  out.set_attributes("/escapes", rest);
  rows_ = out.create_rows("/escapes", escape_columns());
  out.flush();
}

void EscapesOutput::append(H5mdWriter& out, std::span<const Escape> rows) {
  if (!rows_)
    throw std::logic_error(out.path() + ": /escapes: rows appended before the group was made");
  if (rows.empty()) return;
  for (auto& d : doubles_) d.resize(rows.size());
  for (auto& i : ints_) i.resize(rows.size());
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const Escape& e = rows[k];
    doubles_[0][k] = e.time, doubles_[1][k] = e.x, doubles_[2][k] = e.y;
    doubles_[3][k] = e.vx, doubles_[4][k] = e.surface;
    ints_[0][k] = e.id, ints_[1][k] = e.species, ints_[2][k] = e.edge == Edge::left ? 0 : 1;
  }
  out.append_rows(*rows_, rows.size(),
                  {{doubles_[0].data(), nullptr},
                   {nullptr, ints_[0].data()},
                   {nullptr, ints_[1].data()},
                   {nullptr, ints_[2].data()},
                   {doubles_[1].data(), nullptr},
                   {doubles_[2].data(), nullptr},
                   {doubles_[3].data(), nullptr},
                   {doubles_[4].data(), nullptr}});
  out.flush();
  count_ += static_cast<std::int64_t>(rows.size());
}

EscapesComponent::EscapesComponent(const Scene& scene, const Box& box,
                                   const FreeSurfaceComponent& surface)
    : surface_(surface),
      species_(scene.species),
      gravity_(scene.gravity.norm()),
      plate_(box.lo.y()),
      interval_(Measurements::kEscapeSteps * scene.run.time_step),
      tracker_(EscapeOptions::for_channel(*scene.channel, plate_, plate_)),
      tally_(2 * scene.species.size()) {
  spdlog::info("escapes from the stream's edges x = {:.4g}, {:.4g}, every {} steps",
               tracker_.left_edge(), tracker_.right_edge(), Measurements::kEscapeSteps);
}

void EscapesComponent::sample(const Simulation&, Observables& out) {
  // Escape rows up to this frame: those written and those write() appends.
  std::size_t left = written_left_, right = written_right_;
  for (const Escape& e : tracker_.escapes()) ++(e.edge == Edge::left ? left : right);
  out.emplace_back("escapes_left", static_cast<double>(left));
  out.emplace_back("escapes_right", static_cast<double>(right));
}

void EscapesComponent::write(const Simulation&, H5mdWriter& out) {
  if (!output_.created()) describe(out);
  const std::vector<Escape>& rows = tracker_.escapes();
  output_.append(out, rows);
  for (const Escape& e : rows) {
    const bool left = e.edge == Edge::left;
    ++(left ? written_left_ : written_right_);
    Tally& t = tally_[2 * static_cast<std::size_t>(e.species) + (left ? 0 : 1)];
    ++t.count;
    const double u =
        stair::critical_speed(species_[static_cast<std::size_t>(e.species)].diameter, gravity_);
    if (left ? e.vx < -u : e.vx > u) ++t.faster;
  }
  tracker_.clear_escapes();
  const FreeSurface& s = surface_.surface();
  tracker_.set_surface(edge_height(s.left, tracker_.left_edge()),
                       edge_height(s.right, tracker_.right_edge()));
}

void EscapesComponent::finish(H5mdWriter&) {
  for (std::size_t s = 0; s < species_.size(); ++s) {
    const double u = stair::critical_speed(species_[s].diameter, gravity_);
    const Tally& l = tally_[2 * s];
    const Tally& r = tally_[2 * s + 1];
    auto share = [](const Tally& t) {
      return t.count > 0 ? fmt::format("{:.0f}%", 100.0 * t.faster / t.count) : "-";
    };
    spdlog::info(
        "escapes of {} (d = {:.3g}): left {}, right {}; faster outward than sqrt(g d / 2) = "
        "{:.3g}: left {}, right {}",
        species_[s].name, species_[s].diameter, l.count, r.count, u, share(l), share(r));
  }
}

void EscapesComponent::save_state(StateWriter& out) const {
  tracker_.save_state(out);
  out.u64(written_left_), out.u64(written_right_);
  out.u64(tally_.size());
  for (const Tally& t : tally_) out.u64(t.count), out.u64(t.faster);
}

void EscapesComponent::restore_state(StateReader& in) {
  tracker_.restore_state(in);
  written_left_ = in.u64(), written_right_ = in.u64();
  if (in.u64() != tally_.size()) in.fail("escape tallies for another number of species");
  for (Tally& t : tally_) t.count = in.u64(), t.faster = in.u64();
}

// Where the fit is NaN (fewer than 2 columns found on that side: no bed there,
// or a bed up to the top) the plate, so that every crossing above the plate
// counts, and the escape's `surface` says so.
double EscapesComponent::edge_height(const LineFit& line, double x) const {
  const double h = line.at(x);
  return std::isfinite(h) ? h : plate_;
}

// The counts' units and definition, and the empty /escapes group: once, at
// the first frame.
void EscapesComponent::describe(H5mdWriter& out) {
  Attributes counts;
  counts.texts = {{"definition", "rows of /escapes of this edge up to this frame"}};
  for (const char* name : {"escapes_left", "escapes_right"}) {
    out.set_observable_attributes(name, counts);
    out.set_observable_unit(name, "1");
  }
  EscapeTable table;
  for (const Species& s : species_) {
    table.species_names.push_back(s.name);
    table.species_diameters.push_back(s.diameter);
    table.critical_speeds.push_back(stair::critical_speed(s.diameter, gravity_));
  }
  table.attributes.numbers = {{"left_edge", tracker_.left_edge()},
                              {"right_edge", tracker_.right_edge()},
                              {"sample_steps", static_cast<double>(Measurements::kEscapeSteps)},
                              {"sample_interval", interval_},
                              {"plate", plate_}};
  table.attributes.texts = {
      {"definition",
       "a grain escapes the left edge when its x crosses left_edge going left between two "
       "tracker calls (every sample_steps steps) with y above the left surface (the last "
       "frame's fitted line at the edge, the plate where that is NaN; kept per row in "
       "surface), likewise right; time, x, y, vx at the call after the crossing "
       "(docs/measurements.md)"}};
  output_.create(out, table);
}

}  // namespace granflow::measure
