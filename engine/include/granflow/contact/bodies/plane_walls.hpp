// A static body kind: flat walls. Each wall is the half-space
// (x - point) . normal >= 0 and a body of its own (its name takes a material
// row: a contact pair naming it, else "wall"'s); the walls of a scene are one
// contact term.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "granflow/contact/static_bodies.hpp"
#include "granflow/scene.hpp"
#include "granflow/state_io.hpp"

namespace granflow {

class PlaneWalls;

struct PlaneWallsBody {
  using Geometry = PlaneWalls;
  static constexpr const char* kind = "plane_walls";
  std::vector<PlaneWall> walls;  // normals of unit length (validate())

  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const PlaneWall& w : walls) out.push_back(w.name);
    return out;
  }
  // The guard's contact of a grain of radius r with a flat wall: r_eff = r.
  double guard_radius(double r) const { return r; }
  void save(StateWriter& out) const {
    out.u64(walls.size());
    for (const PlaneWall& w : walls) out.str(w.name), out.vec3(w.point), out.vec3(w.normal);
  }
  static PlaneWallsBody restore(StateReader& in) {
    PlaneWallsBody b;
    const std::uint64_t n = in.u64();
    if (n > in.remaining() / 56) in.fail("a set of " + std::to_string(n) + " walls");
    for (std::uint64_t k = 0; k < n; ++k) {
      PlaneWall w;
      w.name = in.str(), w.point = in.vec3(), w.normal = in.vec3();
      b.walls.push_back(std::move(w));
    }
    return b;
  }
};

// The geometry: the planes n . x = c, the domain on the side n points to.
class PlaneWalls {
 public:
  static constexpr const char* name = "grain-wall";
  struct Plane {
    Vec3 n;
    double c;
    std::string name;  // the wall's (empty: unnamed)
  };
  PlaneWalls(const PlaneWallsBody& body, const Box&, double) {
    for (const PlaneWall& w : body.walls)
      planes_.push_back({w.normal, w.normal.dot(w.point), w.name});
  }

  void candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                  std::vector<std::int32_t>& grain, std::vector<std::int32_t>& feature) const {
    for (std::size_t i = begin; i < end; ++i)
      for (std::size_t w = 0; w < planes_.size(); ++w)
        if (planes_[w].n.dot(g.position(i)) - planes_[w].c < g.radius[i] + skin) {
          grain.push_back(static_cast<std::int32_t>(i));
          feature.push_back(static_cast<std::int32_t>(w));
        }
  }
  bool touch(const Grains& g, std::size_t i, std::int32_t w, Touch& t) const {
    const Plane& p = planes_[w];
    const double delta = g.radius[i] - (p.n.dot(g.position(i)) - p.c);
    if (delta <= 0.0) return false;
    t = {p.n, delta, g.radius[i], 2.0 * g.radius[i]};
    return true;
  }
  std::int64_t key(std::int32_t w) const { return w; }
  std::vector<std::string> bodies() const {
    std::vector<std::string> out;
    for (const Plane& p : planes_) out.push_back(p.name);
    return out;
  }
  std::int32_t body(std::int32_t w) const { return w; }
  void reconfigure(const Box&, const BoundaryState&) {}

 private:
  std::vector<Plane> planes_;
};

}  // namespace granflow
