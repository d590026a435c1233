// The peer benchmark's channel state (bench_peer_state prepare writes it, a
// LAMMPS data file: bench/peer/README.md), read back and rebuilt as a
// granflow channel from the file alone: shared by bench_peer_state's timed
// run and bench_ranks (the same state over MPI ranks).
#pragma once

#include <cmath>
#include <cstdint>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/bodies.hpp"
#include "granflow/channel.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"

namespace granflow::peer {

inline constexpr int kCoatingType = 3;  // LAMMPS atom type of the coating spheres

inline std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, sep);)
    if (!item.empty()) out.push_back(item);
  return out;
}

// The preset as an engine scene with the given settling threshold and skin.
inline Scene preset(const std::string& name, double depth, double settle_ke, double skin) {
  PresetOptions opts;
  opts.depth = depth;
  v1::Scene proto = preset_scene(name, opts);
  proto.mutable_channel()->set_settle_kinetic_energy(settle_ke);
  Scene s = scene_from_proto(proto);
  s.run.skin = skin;
  return s;
}

struct Data {
  std::string preset;
  double depth = 0.0;
  // Per atom type (1 large, 2 small, 3 coating): positions etc. in file order.
  struct Atom {
    int type;
    double d, rho;
    Vec3 x, v, w;
  };
  std::vector<Atom> atoms;
};

inline Data read_data(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  Data data;
  std::string line;
  std::getline(in, line);
  for (const std::string& kv : split(line, ' ')) {
    if (kv.rfind("preset=", 0) == 0) data.preset = kv.substr(7);
    if (kv.rfind("depth=", 0) == 0) data.depth = std::atof(kv.c_str() + 6);
  }
  if (data.preset.empty() || data.depth <= 0.0)
    throw std::runtime_error(path + ": not a bench_peer_state file");
  std::map<long, std::size_t> index;
  enum { kHeader, kAtoms, kVelocities } section = kHeader;
  while (std::getline(in, line)) {
    if (line.rfind("Atoms", 0) == 0) {
      section = kAtoms;
      continue;
    }
    if (line.rfind("Velocities", 0) == 0) {
      section = kVelocities;
      continue;
    }
    std::istringstream s(line);
    long id;
    if (section == kHeader || !(s >> id)) continue;
    if (section == kAtoms) {
      Data::Atom a{};
      s >> a.type >> a.d >> a.rho >> a.x.x() >> a.x.y() >> a.x.z();
      index[id] = data.atoms.size();
      data.atoms.push_back(a);
    } else {
      Data::Atom& a = data.atoms.at(index.at(id));
      s >> a.v.x() >> a.v.y() >> a.v.z() >> a.w.x() >> a.w.y() >> a.w.z();
    }
  }
  return data;
}

// Gives the grains of `g` (the preset's random fill, with the file's counts
// per species) the state of the file's grains, species by species. Returns
// the granflow id of each of the file's grains, in file order.
inline std::vector<std::int64_t> load_grains(const Data& data, Grains& g) {
  std::vector<std::int64_t> ids;
  std::map<int, std::vector<std::size_t>> slots;
  for (std::size_t i = 0; i < g.size(); ++i) slots[g.species[i]].push_back(i);
  std::map<int, std::size_t> next;
  for (const auto& a : data.atoms) {
    if (a.type == kCoatingType) continue;
    const int sp = a.type - 1;
    const std::size_t j = slots.at(sp).at(next[sp]++);
    if (std::abs(2.0 * g.radius[j] - a.d) > 1e-12)
      throw std::runtime_error("diameter mismatch for a grain");
    g.set_position(j, a.x);
    g.set_velocity(j, a.v);
    g.set_angular_velocity(j, a.w);
    ids.push_back(g.id[j]);
  }
  for (const auto& [sp, used] : next)
    if (used != slots[sp].size()) throw std::runtime_error("grain count mismatch");
  return ids;
}

// The coating spheres of the file (the inserts; none without).
inline std::size_t coating_count(const Data& data) {
  std::size_t n = 0;
  for (const auto& a : data.atoms) n += a.type == kCoatingType;
  return n;
}

// The preset of the file with its grain counts (species i + 1 in the file is
// species i of the preset, "large" and "small") and the neighbour skin.
inline Scene restart_scene(const Data& data, double skin) {
  std::map<int, std::uint64_t> per_type;
  for (const auto& a : data.atoms)
    if (a.type != kCoatingType) per_type[a.type]++;
  Scene scene = preset(data.preset, data.depth, 1e-2, skin);
  scene.channel->counts.clear();
  for (const auto& [type, n] : per_type)
    scene.channel->counts.emplace_back(scene.species.at(type - 1).name, n);
  return scene;
}

// Into a Simulation of restart_scene(data): the file's grains (load_grains),
// its coating added, the slot opened. Returns the granflow id of each of the
// file's grains, in file order.
inline std::vector<std::int64_t> restart(const Data& data, Simulation& sim) {
  std::vector<Vec3> coating;
  double coating_d = 1.0;
  for (const auto& a : data.atoms)
    if (a.type == kCoatingType) coating.push_back(a.x), coating_d = a.d;
  const std::vector<std::int64_t> ids = load_grains(data, sim.grains());
  sim.rebuild_neighbors();
  if (!coating.empty()) sim.add_body(SphereSetBody{"inserts", coating, 0.5 * coating_d});
  ChannelProtocol protocol(sim);
  protocol.open();
  return ids;
}

}  // namespace granflow::peer
