// Grain state as a structure of arrays. A grain is an index into these arrays;
// the index changes when grains are sorted for locality, the id never does
// (index_of_id maps back). Fixed grains (insert coatings, later) live in their
// own immovable set and never enter the integrator.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "granflow/vec.hpp"

namespace granflow {

struct Grains {
  // Positions, velocities, angular velocities, forces, torques: one array per
  // component so the force and integration loops stream and vectorise.
  std::vector<double> x, y, z;
  std::vector<double> vx, vy, vz;
  std::vector<double> wx, wy, wz;
  std::vector<double> fx, fy, fz;
  std::vector<double> tx, ty, tz;
  std::vector<double> radius;
  std::vector<double> mass;
  std::vector<double> inv_mass;
  std::vector<double> inv_inertia;  // 1 / (2/5 m r^2), solid sphere
  std::vector<std::int32_t> species;
  std::vector<std::int64_t> id;
  std::vector<std::int32_t> index_of_id;  // id -> current index

  std::size_t size() const { return x.size(); }

  Vec3 position(std::size_t i) const { return {x[i], y[i], z[i]}; }
  Vec3 velocity(std::size_t i) const { return {vx[i], vy[i], vz[i]}; }
  Vec3 angular_velocity(std::size_t i) const { return {wx[i], wy[i], wz[i]}; }
  Vec3 force(std::size_t i) const { return {fx[i], fy[i], fz[i]}; }
  Vec3 torque(std::size_t i) const { return {tx[i], ty[i], tz[i]}; }
  void set_position(std::size_t i, const Vec3& p) {
    x[i] = p.x();
    y[i] = p.y();
    z[i] = p.z();
  }
  void set_velocity(std::size_t i, const Vec3& v) {
    vx[i] = v.x();
    vy[i] = v.y();
    vz[i] = v.z();
  }
  void set_angular_velocity(std::size_t i, const Vec3& w) {
    wx[i] = w.x();
    wy[i] = w.y();
    wz[i] = w.z();
  }

  // Appends a grain; returns its index. Ids are assigned in order of addition.
  std::size_t add(const Vec3& pos, const Vec3& vel, const Vec3& omega, double diameter,
                  double density, int species_index);

  // Reorders every array by `order` (new index k holds old grain order[k]).
  void permute(const std::vector<std::int32_t>& order);

  // Removes the grains with drop[i] set and renumbers the ids 0..n-1 in their
  // old order; returns the new id of each old id (-1 for a removed grain).
  std::vector<std::int64_t> remove(const std::vector<char>& drop);

  void clear_forces();

 private:
  // Reused by permute(), so that sorting at rebuilds allocates nothing once
  // warm: one for the doubles per thread.
  std::vector<std::vector<double>> scratch_d_;
  std::vector<std::int32_t> scratch_i_;
  std::vector<std::int64_t> scratch_l_;
};

// Every per-grain array of doubles, in one order: a checkpoint writes them so
// (simulation_state.cpp), and a run over ranks moves grains with all of them
// (domain/).
inline constexpr std::array<std::vector<double> Grains::*, 19> kGrainDoubles{
    &Grains::x,      &Grains::y,    &Grains::z,        &Grains::vx,         &Grains::vy,
    &Grains::vz,     &Grains::wx,   &Grains::wy,       &Grains::wz,         &Grains::fx,
    &Grains::fy,     &Grains::fz,   &Grains::tx,       &Grains::ty,         &Grains::tz,
    &Grains::radius, &Grains::mass, &Grains::inv_mass, &Grains::inv_inertia};

}  // namespace granflow
