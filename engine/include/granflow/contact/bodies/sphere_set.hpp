// A static body kind: a set of fixed spheres, such as the coating of the
// channel's inserts (the body "inserts", all of them).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "granflow/contact/static_bodies.hpp"
#include "granflow/state_io.hpp"

namespace granflow {

class FixedSpheres;

struct SphereSetBody {
  using Geometry = FixedSpheres;
  static constexpr const char* kind = "sphere_set";
  std::string name = "inserts";
  std::vector<Vec3> centres;
  double radius = 0.5;

  std::vector<std::string> names() const { return {name}; }
  // The guard's contact: a grain of radius r on a sphere of radius R,
  // r_eff = r R / (r + R).
  double guard_radius(double r) const { return r * radius / (r + radius); }
  void save(StateWriter& out) const {
    out.str(name);
    out.f64(radius);
    out.u64(centres.size());
    for (const Vec3& c : centres) out.vec3(c);
  }
  static SphereSetBody restore(StateReader& in) {
    SphereSetBody b;
    b.name = in.str();
    b.radius = in.f64();
    const std::uint64_t n = in.u64();
    if (n > in.remaining() / 24) in.fail("a sphere set of " + std::to_string(n) + " centres");
    b.centres.reserve(n);
    for (std::uint64_t k = 0; k < n; ++k) b.centres.push_back(in.vec3());
    return b;
  }
};

// The geometry: the spheres in a static cell grid, with their periodic
// images, so that a grain finds the few it can touch at each rebuild.
class FixedSpheres {
 public:
  static constexpr const char* name = "grain-insert";
  // Positions and radius of the spheres; the box gives the periodic images.
  FixedSpheres(std::vector<Vec3> centres, double radius, const Box& box, double max_grain_radius);
  FixedSpheres(const SphereSetBody& b, const Box& box, double max_grain_radius)
      : FixedSpheres(b.centres, b.radius, box, max_grain_radius) {
    body_name_ = b.name;
  }

  void reconfigure(const Box& box, const BoundaryState&);
  void candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                  std::vector<std::int32_t>& grain, std::vector<std::int32_t>& feature) const;
  bool touch(const Grains& g, std::size_t i, std::int32_t f, Touch& t) const {
    const Vec3 d = g.position(i) - image_[f];
    const double rs = g.radius[i] + radius_;
    const double d2 = d.squaredNorm();
    if (d2 >= rs * rs) return false;
    const double r = std::sqrt(d2);
    t.n = d / r;
    t.delta = rs - r;
    t.r_eff = g.radius[i] * radius_ / rs;
    t.size = 2.0 * std::min(g.radius[i], radius_);
    return true;
  }
  // Images of one sphere share its history key.
  std::int64_t key(std::int32_t f) const { return owner_[f]; }
  std::vector<std::string> bodies() const { return {body_name_}; }
  std::int32_t body(std::int32_t) const { return 0; }

  const std::vector<Vec3>& centres() const { return centres_; }
  double radius() const { return radius_; }

 private:
  void build_grid();

  std::vector<Vec3> centres_;
  double radius_;
  std::string body_name_ = "inserts";
  Box box_;
  double max_grain_radius_;
  // Spheres and their images within reach of the box, binned.
  std::vector<Vec3> image_;
  std::vector<std::int32_t> owner_;
  double cell_ = 1.0;
  Vec3 origin_{0, 0, 0};
  std::array<int, 3> n_{1, 1, 1};
  // The spheres within a cell's 27 of each cell of the grid padded by one on
  // every side (cell (cx, cy, cz) at (cx + 1) + (n_x + 2) ((cy + 1) + ...)):
  // near_items_[near_start_[c], near_start_[c + 1]), in the order the 27
  // cells are scanned (z slowest, then y, then x).
  std::vector<std::int32_t> near_start_, near_items_;
};

}  // namespace granflow
