#include "granflow/domain/decomposition.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <string>

namespace granflow::domain {
namespace {

// A coordinate wrapped into [lo, hi) on a periodic axis.
double wrapped(double c, double lo, double hi) {
  const double l = hi - lo;
  double w = c - l * std::floor((c - lo) / l);
  if (w >= hi) w = lo;  // c a rounding below lo
  return w;
}

struct Splitter {
  std::vector<Vec3> wrapped_pos;  // each grain's centre, wrapped into the box
  double min_width;
  std::vector<SubDomain>& out;

  // The axis to cut: the longest that leaves each side min_width per rank,
  // or the longest of all when none does.
  static int axis(const Vec3& lo, const Vec3& hi, int ranks, double min_width) {
    const Vec3 len = hi - lo;
    int best = -1;
    for (int a = 0; a < 3; ++a)
      if (len[a] >= min_width * ranks && (best < 0 || len[a] > len[best])) best = a;
    if (best >= 0) return best;
    best = 0;
    for (int a = 1; a < 3; ++a)
      if (len[a] > len[best]) best = a;
    return best;
  }

  void split(const Vec3& lo, const Vec3& hi, std::vector<std::size_t>& items, int ranks) {
    if (ranks == 1) {
      out.push_back({lo, hi, items.size()});
      return;
    }
    const int a = axis(lo, hi, ranks, min_width);
    const int below = ranks / 2, above = ranks - below;
    const std::size_t n = items.size();
    const auto k = static_cast<std::size_t>(static_cast<double>(n) * below / ranks);
    const auto coord = [&](std::size_t i) { return wrapped_pos[i][a]; };
    // By the cut axis, ties by index: the same order on every rank.
    const auto less = [&](std::size_t i, std::size_t j) {
      return coord(i) < coord(j) || (coord(i) == coord(j) && i < j);
    };
    double cut = lo[a] + (hi[a] - lo[a]) * below / ranks;  // by volume, without grains to split
    if (k > 0 && k < n) {
      std::nth_element(items.begin(), items.begin() + static_cast<std::ptrdiff_t>(k), items.end(),
                       less);
      const double first_above = coord(items[k]);
      const double last_below = coord(
          *std::max_element(items.begin(), items.begin() + static_cast<std::ptrdiff_t>(k), less));
      cut = 0.5 * (last_below + first_above);
    }
    const double lowest = lo[a] + min_width * below, highest = hi[a] - min_width * above;
    if (lowest <= highest)
      cut = std::clamp(cut, lowest, highest);
    else
      cut = lo[a] + (hi[a] - lo[a]) * below / ranks;
    std::vector<std::size_t> low, high;
    for (std::size_t i : items) (coord(i) < cut ? low : high).push_back(i);
    items.clear();
    items.shrink_to_fit();
    Vec3 mid_hi = hi, mid_lo = lo;
    mid_hi[a] = cut, mid_lo[a] = cut;
    split(lo, mid_hi, low, below);
    split(mid_lo, hi, high, above);
  }
};

bool inside(const SubDomain& d, const Box& box, const Vec3& p) {
  for (int a = 0; a < 3; ++a) {
    if (p[a] < d.lo[a]) return false;
    // The box's own hi belongs to the last sub-domain along the axis.
    if (p[a] > d.hi[a] || (p[a] == d.hi[a] && d.hi[a] != box.hi[a])) return false;
  }
  return true;
}

// A point wrapped on the periodic axes and brought onto the face it lies
// beyond on the open ones. `grain` names it in the error (kPoint: no grain).
constexpr std::size_t kPoint = static_cast<std::size_t>(-1);
Vec3 in_box(const Box& box, const Vec3& p, std::size_t grain) {
  Vec3 q = p;
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(p[a])) {
      const std::string what =
          grain == kPoint ? std::string("a point") : "grain " + std::to_string(grain);
      throw std::out_of_range(what + " at " + std::to_string(p[a]) + " on axis " + "xyz"[a] +
                              ": not a finite position");
    }
    if (box.periodic[a])
      q[a] = wrapped(p[a], box.lo[a], box.hi[a]);
    else
      q[a] = std::clamp(p[a], box.lo[a], box.hi[a]);  // beyond an open face: the face's
  }
  return q;
}

}  // namespace

int Decomposition::owner(const Vec3& p) const {
  const Vec3 q = in_box(box, p, kPoint);
  for (std::size_t r = 0; r < domains.size(); ++r)
    if (inside(domains[r], box, q)) return static_cast<int>(r);
  throw std::out_of_range("no sub-domain holds the point");  // the sub-domains tile the box
}

double Decomposition::gap(const SubDomain& s, int a, double c) const {
  const bool open = !box.periodic[a];
  if (c < s.lo[a]) return open && s.lo[a] == box.lo[a] ? 0.0 : s.lo[a] - c;
  if (c > s.hi[a]) return open && s.hi[a] == box.hi[a] ? 0.0 : c - s.hi[a];
  return 0.0;
}

double Decomposition::imbalance() const {
  std::size_t total = 0, most = 0;
  for (const SubDomain& d : domains) total += d.grains, most = std::max(most, d.grains);
  if (total == 0) return std::numeric_limits<double>::quiet_NaN();
  return static_cast<double>(most) * static_cast<double>(domains.size()) /
         static_cast<double>(total);
}

Decomposition bisect(const Box& box, std::span<const double> x, std::span<const double> y,
                     std::span<const double> z, int ranks, double min_width) {
  if (ranks < 1) throw std::invalid_argument("ranks " + std::to_string(ranks) + " must be >= 1");
  if (x.size() != y.size() || x.size() != z.size())
    throw std::invalid_argument("positions: x, y and z of different lengths");
  if (!std::isfinite(min_width) || min_width < 0.0)
    throw std::invalid_argument("min_width " + std::to_string(min_width) +
                                " must be finite and >= 0");
  Decomposition d;
  d.box = box;
  Splitter s{{}, min_width, d.domains};
  s.wrapped_pos.resize(x.size());
  std::vector<std::size_t> items(x.size());
  std::iota(items.begin(), items.end(), std::size_t{0});
  for (std::size_t i = 0; i < x.size(); ++i) {
    try {
      s.wrapped_pos[i] = in_box(box, Vec3(x[i], y[i], z[i]), i);
    } catch (const std::out_of_range& e) {
      throw std::invalid_argument(std::string("positions: ") + e.what());
    }
  }
  s.split(box.lo, box.hi, items, ranks);
  return d;
}

std::vector<std::size_t> ghost_counts(const Decomposition& d, std::span<const double> x,
                                      std::span<const double> y, std::span<const double> z,
                                      double range) {
  std::vector<std::size_t> out(d.domains.size(), 0);
  const Vec3 len = d.box.length();
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Vec3 raw(x[i], y[i], z[i]);
    const Vec3 q = in_box(d.box, raw, i);
    const int own = d.owner(q);
    Vec3 p = q;  // wrapped on periodic axes; beyond an open face where it is
    for (int a = 0; a < 3; ++a)
      if (!d.box.periodic[a]) p[a] = raw[a];
    for (std::size_t r = 0; r < d.domains.size(); ++r) {
      if (static_cast<int>(r) == own) continue;
      const SubDomain& s = d.domains[r];
      double dist2 = 0.0;
      for (int a = 0; a < 3; ++a) {
        double best = std::numeric_limits<double>::infinity();
        for (int image = -1; image <= 1; ++image) {
          if (image != 0 && !d.box.periodic[a]) continue;
          best = std::min(best, d.gap(s, a, p[a] + image * len[a]));
        }
        dist2 += best * best;
      }
      if (dist2 < range * range) ++out[r];
    }
  }
  return out;
}

}  // namespace granflow::domain
