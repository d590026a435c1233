#include "granflow/domain/halo.hpp"

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

namespace granflow::domain {
namespace {

void check_lengths(std::span<const double> x, std::span<const double> y,
                   std::span<const double> z) {
  if (x.size() != y.size() || x.size() != z.size())
    throw std::invalid_argument("positions: x, y and z of different lengths");
}

}  // namespace

std::array<bool, 3> uncut_axes(const Decomposition& d) {
  std::array<bool, 3> uncut{true, true, true};
  for (const SubDomain& s : d.domains)
    for (int a = 0; a < 3; ++a)
      if (s.lo[a] != d.box.lo[a] || s.hi[a] != d.box.hi[a]) uncut[a] = false;
  return uncut;
}

std::vector<std::vector<std::uint32_t>> migrants(const Decomposition& d, int self,
                                                 std::span<const double> x,
                                                 std::span<const double> y,
                                                 std::span<const double> z) {
  check_lengths(x, y, z);
  std::vector<std::vector<std::uint32_t>> out(d.domains.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    int r;
    try {
      r = d.owner(Vec3(x[i], y[i], z[i]));
    } catch (const std::out_of_range& e) {
      throw std::invalid_argument("grain " + std::to_string(i) + ": " + e.what());
    }
    if (r != self) out[static_cast<std::size_t>(r)].push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

std::vector<std::vector<Ghost>> ghosts(const Decomposition& d, int self, std::span<const double> x,
                                       std::span<const double> y, std::span<const double> z,
                                       double reach) {
  check_lengths(x, y, z);
  if (!std::isfinite(reach) || reach < 0.0)
    throw std::invalid_argument("reach " + std::to_string(reach) + " must be finite and >= 0");
  const std::array<bool, 3> uncut = uncut_axes(d);
  const Vec3 len = d.box.length();
  // The shifts to try per axis: -1, 0, 1 on a cut periodic axis, 0 elsewhere.
  std::array<int, 3> smin{}, smax{};
  for (int a = 0; a < 3; ++a)
    if (d.box.periodic[a] && !uncut[a]) smin[a] = -1, smax[a] = 1;
  const double reach2 = reach * reach;
  std::vector<std::vector<Ghost>> out(d.domains.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Vec3 p(x[i], y[i], z[i]);
    for (int a = 0; a < 3; ++a)
      if (!std::isfinite(p[a]))
        throw std::invalid_argument("grain " + std::to_string(i) + " at " + std::to_string(p[a]) +
                                    " on axis " + "xyz"[a] + ": not a finite position");
    for (std::size_t r = 0; r < d.domains.size(); ++r) {
      if (static_cast<int>(r) == self) continue;  // its own images are its search's
      const SubDomain& s = d.domains[r];
      int found = -1;
      for (int sz = smin[2]; sz <= smax[2] && found < 0; ++sz)
        for (int sy = smin[1]; sy <= smax[1] && found < 0; ++sy)
          for (int sx = smin[0]; sx <= smax[0] && found < 0; ++sx) {
            const std::array<int, 3> sh{sx, sy, sz};
            double dist2 = 0.0;
            for (int a = 0; a < 3; ++a) {
              const double g = d.gap(s, a, p[a] + sh[a] * len[a]);
              dist2 += g * g;
            }
            if (dist2 < reach2) found = (sx + 1) + 3 * (sy + 1) + 9 * (sz + 1);
          }
      if (found >= 0)
        out[r].push_back({static_cast<std::uint32_t>(i), static_cast<std::uint8_t>(found)});
    }
  }
  return out;
}

void drop_grains(Grains& g, const std::vector<char>& drop) {
  if (drop.size() != g.size())
    throw std::invalid_argument("drop_grains: a mask of " + std::to_string(drop.size()) + " for " +
                                std::to_string(g.size()) + " grains");
  std::size_t kept = 0;
  for (std::size_t i = 0; i < g.size(); ++i) {
    const auto id = static_cast<std::size_t>(g.id[i]);
    if (drop[i]) {
      g.index_of_id[id] = -1;
      continue;
    }
    for (auto m : kGrainDoubles) (g.*m)[kept] = (g.*m)[i];
    g.species[kept] = g.species[i];
    g.id[kept] = g.id[i];
    g.index_of_id[id] = static_cast<std::int32_t>(kept);
    ++kept;
  }
  for (auto m : kGrainDoubles) (g.*m).resize(kept);
  g.species.resize(kept), g.id.resize(kept);
}

void append_grains(Grains& g, const Grains& more) {
  for (std::size_t k = 0; k < more.size(); ++k) {
    const std::int64_t id = more.id[k];
    const auto u = static_cast<std::size_t>(id);
    if (id < 0 || (u < g.index_of_id.size() && g.index_of_id[u] >= 0))
      throw std::invalid_argument("append_grains: grain id " + std::to_string(id) +
                                  (id < 0 ? " < 0" : " is here already"));
    if (u >= g.index_of_id.size()) g.index_of_id.resize(u + 1, -1);
    g.index_of_id[u] = static_cast<std::int32_t>(g.size());
    for (auto m : kGrainDoubles) (g.*m).push_back((more.*m)[k]);
    g.species.push_back(more.species[k]);
    g.id.push_back(id);
  }
}

}  // namespace granflow::domain
