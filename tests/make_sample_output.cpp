// make_sample_output: writes a small output file the way granflow-engine run
// does for a channel scene, through the real H5mdWriter, XDMF sidecars,
// FieldSampler, FieldAverager, region_composition and exponential fit, but
// with grains moved by a prescribed flow instead of the DEM (seconds, not
// hours), for the ParaView and figure tests.
//
//   make_sample_output OUT.h5 [B A]
//
// 240 grains (diameters 1 and 0.5, alternating) on a lattice in a 16 x 24 x 3
// box periodic in y and z, 13 frames at t = 0, 1, ..., 12, fields in 8 x 12
// bins of 2 x 2, averaged over windows of 4 (the CLI's rule: a window ends
// with the first sample at or after its end), so 3 windows. The exit
// observables follow (n_l - n_s)(t) = B (1 - e^{-A t}) (default B = 0.4,
// A = 0.3) plus a small deterministic wiggle, rounded to 50 classified grains,
// and /observables/exit_difference carries the fit's attributes as the CLI
// stores them. Exit codes: 0 written, 1 failed, 2 bad command line.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <utility>
#include <vector>

#include "granflow/fit_attributes.hpp"
#include "granflow/h5md_writer.hpp"
#include "granflow/measure/exponential_fit.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/output.hpp"

using namespace granflow;

namespace {

constexpr double kWidth = 16.0, kHeight = 24.0, kDepth = 3.0;
constexpr int kFrames = 13;
constexpr double kWindow = 4.0;
constexpr int kExitGrains = 50;

Box sample_box() {
  Box b;
  b.lo = Vec3(0, 0, 0);
  b.hi = Vec3(kWidth, kHeight, kDepth);
  b.periodic = {false, true, true};
  return b;
}

// 16 columns x 15 rows; even ids large (species 0, d = 1), odd small (d = 0.5).
Grains lattice() {
  Grains g;
  int id = 0;
  for (int j = 0; j < 15; ++j)
    for (int i = 0; i < 16; ++i, ++id) {
      const bool large = id % 2 == 0;
      g.add(Vec3(0.5 + i, 0.5 + j, 1.5), Vec3::Zero(), Vec3::Zero(), large ? 1.0 : 0.5, 1.0,
            large ? 0 : 1);
    }
  return g;
}

// A converging flow towards the slot at x = W plus a per-grain wiggle, so that
// the bins have temperatures and shear.
Vec3 flow(double x, double y, std::size_t id, double t) {
  const double w = 0.5 * kWidth, s = (x - w) / w;
  const double wiggle = 0.05 * std::sin(1.3 * static_cast<double>(id) + 2.0 * t);
  return Vec3(-0.2 * s * std::exp(-y / 6.0) + wiggle,
              -0.3 - 0.4 * std::exp(-s * s * 4.0) + 0.5 * wiggle, 0.2 * wiggle);
}

void move(Grains& g, double t, double dt) {
  for (std::size_t i = 0; i < g.size(); ++i) {
    const Vec3 v = flow(g.x[i], g.y[i], static_cast<std::size_t>(g.id[i]), t);
    double y = g.y[i] + v.y() * dt;
    y -= kHeight * std::floor(y / kHeight);  // periodic in y
    const double x = std::clamp(g.x[i] + v.x() * dt, 0.3, kWidth - 0.3);
    g.set_position(i, Vec3(x, y, g.z[i]));
    g.set_velocity(i, v);
    g.set_angular_velocity(i, Vec3(0, 0, -v.x()));
  }
}

// (n_l, n_s) of the exit region at time t: the model, rounded to whole grains.
std::pair<int, int> exit_counts(double t, double b, double a) {
  const double d = b * (1.0 - std::exp(-a * t)) + 0.02 * std::sin(1.7 * t);
  const int n_large = static_cast<int>(std::lround(0.5 * kExitGrains * (1.0 + d)));
  return {n_large, kExitGrains - n_large};
}

void write_sample(const std::string& path, double b, double a) {
  const Box box = sample_box();
  Grains g = lattice();
  const std::vector<Species> species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  const measure::SpeciesClasses classes = measure::SpeciesClasses::by_diameter(species);
  measure::FieldSampler sampler(measure::make_bin_grid(box), classes, kDepth);
  measure::FieldAverager averager(sampler.grid());
  H5mdWriter out(path, box, "{\"name\": \"make_sample_output\"}", H5mdOptions{.xdmf = true});
  measure::FieldsOutput fields(box, sampler.grid());
  measure::AveragesOutput averages(box, sampler.grid());
  std::vector<double> times, differences;
  double window_end = kWindow;
  for (int f = 0; f < kFrames; ++f) {
    const double t = f;
    if (f > 0) move(g, t, 1.0);
    const auto [n_large, n_small] = exit_counts(t, b, a);
    const double difference = static_cast<double>(n_large - n_small) / kExitGrains;
    times.push_back(t);
    differences.push_back(difference);
    const Observables obs = {{"kinetic_energy", 10.0 + t},
                             {"exit_n_large", static_cast<double>(n_large)},
                             {"exit_n_small", static_cast<double>(n_small)},
                             {"exit_difference", difference}};
    const std::int64_t step = 10000 * f;
    out.write_frame(step, t, g, obs);
    const measure::FieldSample& sample = sampler.sample(g, t);
    fields.write(out, step, t, sample);
    averager.add(sample);
    if (t >= window_end) {
      averages.write(out, averager.average());
      averager.reset();
      window_end += kWindow;
    }
  }
  if (averager.samples() > 0) averages.write(out, averager.average());
  out.set_observable_attributes(
      "exit_difference", fit_attributes(fit::fit_saturating_exponential(times, differences)));
  std::string sidecars;
  for (const std::string& s : out.sidecar_paths()) sidecars += ", " + s;
  std::printf("wrote %s%s\n", path.c_str(), sidecars.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2 && argc != 4) {
    std::fprintf(stderr, "usage: make_sample_output OUT.h5 [B A]\n");
    return 2;
  }
  try {
    const double b = argc == 4 ? std::atof(argv[2]) : 0.4;
    const double a = argc == 4 ? std::atof(argv[3]) : 0.3;
    write_sample(argv[1], b, a);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "make_sample_output: %s\n", e.what());
    return 1;
  }
}
