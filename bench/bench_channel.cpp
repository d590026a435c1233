// The channel scene's cost per step without and with inserts, from the same
// settled bed (the same fill seed, settled twice on one thread, so the two
// beds are identical). Prints, for each variant, particle-steps per second,
// seconds per step, the contacts of each term and the seconds per contact; an
// insert scene's extra cost per step should be what its extra contacts explain.
//
//   bench_channel [--preset-with two-inserts-L15] [--depth 3] [--settle-ke 1e-3]
//                 [--steps 3000] [--warmup 2]
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>

#include "granflow/channel.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"

using namespace granflow;

namespace {

struct Figures {
  std::size_t grains = 0;
  double seconds_per_step = 0.0;
  std::map<std::string, std::size_t> contacts;
};

Figures measure(const std::string& preset, double depth, double settle_ke, long steps,
                double warmup) {
  PresetOptions opts;
  opts.depth = depth;
  v1::Scene proto = preset_scene(preset, opts);
  proto.mutable_channel()->set_settle_kinetic_energy(settle_ke);
  Simulation sim(scene_from_proto(proto));
  ChannelProtocol protocol(sim);
  const SettleReport settled = protocol.settle();
  protocol.place_inserts();
  protocol.open();
  sim.advance(static_cast<std::int64_t>(warmup / sim.dt()));
  const auto t0 = std::chrono::steady_clock::now();
  sim.advance(steps);
  Figures f;
  f.seconds_per_step =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / steps;
  f.grains = sim.grains().size();
  for (const auto& t : sim.terms()) f.contacts[t->name()] = t->stats(sim.grains()).contacts;
  std::printf("%s: settled in %.1f (bed %.2f), %zu grains\n", preset.c_str(), settled.time,
              settled.bed_height, f.grains);
  return f;
}

}  // namespace

int main(int argc, char** argv) {
  std::string with = "two-inserts-L15";
  double depth = 3.0, settle_ke = 1e-3, warmup = 2.0;
  long steps = 3000;
  for (int a = 1; a + 1 < argc; a += 2) {
    if (!std::strcmp(argv[a], "--preset-with")) with = argv[a + 1];
    else if (!std::strcmp(argv[a], "--depth")) depth = std::atof(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--settle-ke")) settle_ke = std::atof(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--steps")) steps = std::atol(argv[a + 1]);
    else if (!std::strcmp(argv[a], "--warmup")) warmup = std::atof(argv[a + 1]);
    else { std::fprintf(stderr, "unknown option %s\n", argv[a]); return 2; }
  }
  omp_set_num_threads(1);
  const Figures a = measure("no-insert", depth, settle_ke, steps, warmup);
  const Figures b = measure(with, depth, settle_ke, steps, warmup);
  auto total = [](const Figures& f) {
    std::size_t n = 0;
    for (const auto& [name, c] : f.contacts) n += c;
    return n;
  };
  for (const auto* f : {&a, &b}) {
    std::printf("%-16s %7zu grains %9.3g s/step %9.3g p-s/s  contacts:",
                f == &a ? "no-insert" : with.c_str(), f->grains, f->seconds_per_step,
                f->grains / f->seconds_per_step);
    for (const auto& [name, c] : f->contacts) std::printf(" %s %zu", name.c_str(), c);
    std::printf("  (%.3g s per contact)\n", f->seconds_per_step / total(*f));
  }
  std::printf("extra cost per step with inserts: %+.1f%%; extra contacts: %+.1f%%\n",
              100.0 * (b.seconds_per_step / a.seconds_per_step - 1.0),
              100.0 * (static_cast<double>(total(b)) / total(a) - 1.0));
  return 0;
}
