// What splitting a settled channel over R ranks would cost in communication
// (issue 36): the recursive bisection by grain count
// (granflow/domain/decomposition.hpp) of a bed read from a LAMMPS data file
// (bench/peer's state: `bench_peer_state prepare` writes out/peer/B<depth>/
// bed.data), and for each R the grains per rank, the imbalance, and the
// ghosts each rank must receive per step (the grains of other ranks within
// the interaction range plus the skin of its sub-domain), with the bytes
// that is at 13 doubles per ghost (position, velocity, angular velocity,
// radius, mass, inverse inertia, id) and how the ghosts compare with the
// rank's own grains. The flow's boundaries: walls in x, periodic in y (the
// height, once the slot is open) and z (the depth).
//
//   bench_decomposition DATA [--ranks 1,2,3,4,6,8] [--range 1] [--skin 0.1] [--replicate K]
//
// --replicate K: the bed K times along its periodic depth (z), a channel K
// times deeper (weak scaling: K times the grains, bench/scaling.py).
// Each RESULT line also gives, over the ranks, the most grains a rank steps
// (its own and its ghosts: work_max) and the most ranks one receives ghosts
// from (neighbours_max: its messages per step).
//
// --range: the largest distance between centres of touching grains (the
// large grains' diameter); --skin: the Verlet skin in the same unit (the
// engine's default run.skin, 0.1 of the largest diameter). Each sub-domain is
// kept at least range + skin wide per rank along each cut.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "granflow/domain/decomposition.hpp"

using namespace granflow;

namespace {

struct Bed {
  Box box;
  std::vector<double> x, y, z;
};

// The box and the Atoms section of a LAMMPS data file (atom_style sphere:
// id type diameter density x y z [ix iy iz]).
Bed read_data(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  Bed bed;
  std::string line;
  bool atoms = false;
  std::size_t expected = 0;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    double lo = 0, hi = 0;
    std::string a, b;
    if (!atoms) {
      if (line.find("atoms") != std::string::npos && (s >> expected)) continue;
      std::istringstream t(line);
      if ((t >> lo >> hi >> a >> b) && b.size() == 3 && b[1] == 'h' && b[2] == 'i') {
        const int axis = a[0] - 'x';
        if (axis >= 0 && axis < 3) bed.box.lo[axis] = lo, bed.box.hi[axis] = hi;
      }
      if (line.rfind("Atoms", 0) == 0) atoms = true;
      continue;
    }
    if (line.rfind("Velocities", 0) == 0) break;
    long id = 0;
    int type = 0;
    double d = 0, rho = 0, px = 0, py = 0, pz = 0;
    if (!(s >> id >> type >> d >> rho >> px >> py >> pz)) continue;
    bed.x.push_back(px), bed.y.push_back(py), bed.z.push_back(pz);
  }
  if (bed.x.size() != expected)
    throw std::runtime_error(path + ": " + std::to_string(bed.x.size()) +
                             " atoms read, the header says " + std::to_string(expected));
  bed.box.periodic = {false, true, true};
  return bed;
}

std::vector<int> parse_list(const char* text) {
  std::vector<int> out;
  std::stringstream s(text);
  std::string item;
  while (std::getline(s, item, ',')) out.push_back(std::atoi(item.c_str()));
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || argv[1][0] == '-') {
    std::fprintf(stderr,
                 "usage: bench_decomposition DATA [--ranks 1,2,3,4,6,8] [--range 1] "
                 "[--skin 0.1]\n");
    return 2;
  }
  std::vector<int> ranks = {1, 2, 3, 4, 6, 8};
  double range = 1.0, skin = 0.1;
  int replicate = 1;
  for (int i = 2; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--ranks"))
      ranks = parse_list(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--range"))
      range = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--skin"))
      skin = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--replicate"))
      replicate = std::atoi(argv[i + 1]);
    else {
      std::fprintf(stderr, "bench_decomposition: unknown flag %s\n", argv[i]);
      return 2;
    }
  }
  Bed bed = read_data(argv[1]);
  if (replicate > 1) {
    const double depth = bed.box.length().z();
    const std::size_t n = bed.x.size();
    for (int k = 1; k < replicate; ++k)
      for (std::size_t i = 0; i < n; ++i) {
        bed.x.push_back(bed.x[i]), bed.y.push_back(bed.y[i]);
        bed.z.push_back(bed.z[i] + k * depth);
      }
    bed.box.hi.z() = bed.box.lo.z() + replicate * depth;
  }
  const double reach = range + skin;
  std::printf("%zu grains, box [%g, %g] x [%g, %g] x [%g, %g], ghosts within %g\n", bed.x.size(),
              bed.box.lo.x(), bed.box.hi.x(), bed.box.lo.y(), bed.box.hi.y(), bed.box.lo.z(),
              bed.box.hi.z(), reach);
  std::printf("%6s %10s %10s %12s %12s %12s %14s %10s\n", "ranks", "grains/rk", "imbalance",
              "ghosts max", "ghosts mean", "ghost/own", "bytes/step/rk", "split ms");
  for (const int r : ranks) {
    const auto t0 = std::chrono::steady_clock::now();
    const domain::Decomposition d = domain::bisect(bed.box, bed.x, bed.y, bed.z, r, reach);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    const std::vector<std::size_t> g = domain::ghost_counts(d, bed.x, bed.y, bed.z, reach);
    std::size_t most = 0, total = 0;
    double worst_share = 0.0;
    for (std::size_t k = 0; k < g.size(); ++k) {
      most = std::max(most, g[k]), total += g[k];
      if (d.domains[k].grains)
        worst_share = std::max(worst_share, static_cast<double>(g[k]) / d.domains[k].grains);
    }
    const double mean = static_cast<double>(total) / r;
    std::size_t work = 0;
    for (std::size_t k = 0; k < g.size(); ++k) work = std::max(work, d.domains[k].grains + g[k]);
    // The sub-domains within reach of each other (across periodic faces too):
    // each one's ghosts come from those.
    std::size_t neighbours = 0;
    const Vec3 len = bed.box.length();
    for (std::size_t a = 0; a < d.domains.size(); ++a) {
      std::size_t near = 0;
      for (std::size_t b = 0; b < d.domains.size(); ++b) {
        if (a == b) continue;
        double gap2 = 0.0;
        for (int ax = 0; ax < 3; ++ax) {
          const double lo_a = d.domains[a].lo[ax], hi_a = d.domains[a].hi[ax];
          double best = 1e300;
          for (int shift = -1; shift <= 1; ++shift) {
            if (shift != 0 && !bed.box.periodic[ax]) continue;
            const double lo_b = d.domains[b].lo[ax] + shift * len[ax];
            const double hi_b = d.domains[b].hi[ax] + shift * len[ax];
            best = std::min(best, std::max({0.0, lo_b - hi_a, lo_a - hi_b}));
          }
          gap2 += best * best;
        }
        near += gap2 < reach * reach;
      }
      neighbours = std::max(neighbours, near);
    }
    std::printf("%6d %10.0f %10.3f %12zu %12.0f %12.3f %14.0f %10.2f\n", r,
                static_cast<double>(bed.x.size()) / r, d.imbalance(), most, mean, worst_share,
                13.0 * 8.0 * static_cast<double>(most), ms);
    std::printf("RESULT ranks=%d grains=%zu imbalance=%.4f ghosts_max=%zu ghosts_mean=%.1f "
                "work_max=%zu neighbours_max=%zu\n",
                r, bed.x.size(), d.imbalance(), most, mean, work, neighbours);
  }
  return 0;
}
