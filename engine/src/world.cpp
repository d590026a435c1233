#include "granflow/world.hpp"

#include <cmath>
#include <numbers>

#include "granflow/parallel.hpp"

namespace granflow {

std::size_t Grains::add(const Vec3& pos, const Vec3& vel, const Vec3& omega, double diameter,
                        double density, int species_index) {
  const std::size_t i = size();
  x.push_back(pos.x()), y.push_back(pos.y()), z.push_back(pos.z());
  vx.push_back(vel.x()), vy.push_back(vel.y()), vz.push_back(vel.z());
  wx.push_back(omega.x()), wy.push_back(omega.y()), wz.push_back(omega.z());
  fx.push_back(0), fy.push_back(0), fz.push_back(0);
  tx.push_back(0), ty.push_back(0), tz.push_back(0);
  const double r = 0.5 * diameter;
  const double m = density * (4.0 / 3.0) * std::numbers::pi * r * r * r;
  radius.push_back(r);
  mass.push_back(m);
  inv_mass.push_back(1.0 / m);
  inv_inertia.push_back(1.0 / (0.4 * m * r * r));
  species.push_back(species_index);
  id.push_back(static_cast<std::int64_t>(i));
  index_of_id.push_back(static_cast<std::int32_t>(i));
  return i;
}

namespace {
template <class T>
void apply(std::vector<T>& v, const std::vector<std::int32_t>& order, std::vector<T>& scratch) {
  scratch.resize(order.size());
  for (std::size_t k = 0; k < order.size(); ++k) scratch[k] = v[order[k]];
  v.swap(scratch);
}
}  // namespace

// The arrays dealt round the threads, each thread with its scratch.
void Grains::permute(const std::vector<std::int32_t>& order) {
  std::vector<double>* const doubles[] = {&x,  &y,      &z,    &vx,       &vy,         &vz, &wx,
                                          &wy, &wz,     &fx,   &fy,       &fz,         &tx, &ty,
                                          &tz, &radius, &mass, &inv_mass, &inv_inertia};
  constexpr int kDoubles = sizeof doubles / sizeof doubles[0];
  const int threads = threads_for(order.size());
  if (scratch_d_.size() < static_cast<std::size_t>(threads)) scratch_d_.resize(threads);
#pragma omp parallel for schedule(static, 1) num_threads(threads)
  for (int a = 0; a < kDoubles + 2; ++a) {
    if (a < kDoubles) apply(*doubles[a], order, scratch_d_[omp_get_thread_num()]);
    else if (a == kDoubles) apply(species, order, scratch_i_);
    else apply(id, order, scratch_l_);
  }
  for (std::size_t k = 0; k < id.size(); ++k) index_of_id[id[k]] = static_cast<std::int32_t>(k);
}

std::vector<std::int64_t> Grains::remove(const std::vector<char>& drop) {
  // Keep the survivors in id order, so renumbering preserves it.
  std::vector<std::int64_t> new_of_old(index_of_id.size(), -1);
  std::vector<std::int32_t> keep;
  for (std::size_t old = 0; old < index_of_id.size(); ++old) {
    const std::int32_t i = index_of_id[old];
    if (!drop[i]) {
      new_of_old[old] = static_cast<std::int64_t>(keep.size());
      keep.push_back(i);
    }
  }
  permute(keep);  // now index k holds the survivor of new id k
  for (std::size_t k = 0; k < keep.size(); ++k) id[k] = static_cast<std::int64_t>(k);
  index_of_id.resize(keep.size());
  for (std::size_t k = 0; k < keep.size(); ++k) index_of_id[k] = static_cast<std::int32_t>(k);
  return new_of_old;
}

void Grains::clear_forces() {
  for (auto* v : {&fx, &fy, &fz, &tx, &ty, &tz}) std::fill(v->begin(), v->end(), 0.0);
}

}  // namespace granflow
