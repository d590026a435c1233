// Tangential spring history keyed by grain ids, used to carry each contact's
// stored displacement across a neighbour-list rebuild (grain indices change
// when grains are sorted; ids never do). The key b is the partner grain's id,
// or a negative code for a boundary feature.
#pragma once

#include <bit>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/vec.hpp"

namespace granflow {

// Whether a contact's stored displacement is kept by a stash: anything but +0
// in every component, bit for bit. (A -0 is kept, so that a list restored
// from a checkpoint holds the very bits the saved list held.)
// (+0 is the one double whose bits are all zero; the test on the bits has no
// branch, so a loop of it vectorises.)
inline bool carries_history(double x, double y, double z) {
  return (std::bit_cast<std::uint64_t>(x) | std::bit_cast<std::uint64_t>(y) |
          std::bit_cast<std::uint64_t>(z)) != 0;
}

class HistoryStash {
 public:
  // Starts a new stash for grain ids in [0, id_count).
  void begin(std::size_t id_count) {
    id_count_ = id_count;
    a_.clear(), b_.clear(), h_.clear();
  }
  void add(std::int64_t a, std::int64_t b, const Vec3& xi) {
    a_.push_back(a), b_.push_back(b), h_.push_back(xi);
  }
  // Or, for a stash filled by threads at once: room for `entries` after
  // begin(), then set() each (a disjoint range per thread), then seal().
  void resize(std::size_t entries) { a_.resize(entries), b_.resize(entries), h_.resize(entries); }
  void set(std::size_t e, std::int64_t a, std::int64_t b, const Vec3& xi) {
    a_[e] = a, b_[e] = b, h_[e] = xi;
  }
  // Groups the entries by a (a counting sort) so that find() scans a's few.
  void seal() {
    start_.assign(id_count_ + 1, 0);
    for (std::int64_t a : a_) ++start_[a + 1];
    for (std::size_t k = 0; k < id_count_; ++k) start_[k + 1] += start_[k];
    slot_.resize(a_.size());
    cursor_.assign(start_.begin(), start_.end() - 1);
    for (std::size_t e = 0; e < a_.size(); ++e)
      slot_[cursor_[a_[e]]++] = static_cast<std::int32_t>(e);
  }
  // The stored displacement of pair (a, b), as seen from a; zero if none.
  Vec3 find(std::int64_t a, std::int64_t b) const {
    if (a_.empty()) return Vec3::Zero();
    for (std::int32_t s = start_[a]; s < start_[a + 1]; ++s)
      if (b_[slot_[s]] == b) return h_[slot_[s]];
    return Vec3::Zero();
  }
  std::size_t size() const { return a_.size(); }
  std::size_t id_count() const { return id_count_; }

  // The entries in the order they were added (checkpoints write them so).
  const std::vector<std::int64_t>& keys_a() const { return a_; }
  const std::vector<std::int64_t>& keys_b() const { return b_; }
  const std::vector<Vec3>& values() const { return h_; }
  // Replaces the entries (read back from a checkpoint) and seals. Throws
  // std::invalid_argument for mismatched sizes or an a outside [0, id_count).
  void assign(std::size_t id_count, std::vector<std::int64_t> a, std::vector<std::int64_t> b,
              std::vector<Vec3> h) {
    if (a.size() != b.size() || a.size() != h.size())
      throw std::invalid_argument("HistoryStash::assign: key and value counts differ");
    for (const std::int64_t k : a)
      if (k < 0 || static_cast<std::size_t>(k) >= id_count)
        throw std::invalid_argument("HistoryStash::assign: grain id " + std::to_string(k) +
                                    " outside [0, " + std::to_string(id_count) + ")");
    id_count_ = id_count;
    a_ = std::move(a), b_ = std::move(b), h_ = std::move(h);
    seal();
  }

  // Renames the grain ids after grains were removed: new_of_old[id] is the new
  // id, or -1 for a removed grain, whose entries are dropped. Negative keys b
  // (boundary features) are kept as they are.
  void remap(const std::vector<std::int64_t>& new_of_old, std::size_t new_id_count) {
    std::size_t w = 0;
    for (std::size_t e = 0; e < a_.size(); ++e) {
      const std::int64_t a = new_of_old[a_[e]];
      const std::int64_t b = b_[e] >= 0 ? new_of_old[b_[e]] : b_[e];
      if (a < 0 || (b_[e] >= 0 && b < 0)) continue;
      a_[w] = a, b_[w] = b, h_[w] = h_[e], ++w;
    }
    a_.resize(w), b_.resize(w), h_.resize(w);
    id_count_ = new_id_count;
    seal();
  }

 private:
  std::size_t id_count_ = 0;
  std::vector<std::int64_t> a_, b_;
  std::vector<Vec3> h_;
  std::vector<std::int32_t> start_, slot_, cursor_;
};

}  // namespace granflow
