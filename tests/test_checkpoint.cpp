// Checkpoints of the engine library: a world saved at a step, continued, and
// the same world restored into a fresh Simulation and continued, must agree
// bit for bit (same thread count); and broken checkpoints are refused.
#include <gtest/gtest.h>
#include <omp.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "granflow/channel.hpp"
#include "granflow/h5md_writer.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/output.hpp"
#include "granflow/parallel.hpp"
#include "granflow/state_io.hpp"
#include "granflow/xdmf.hpp"
#include "h5_dump.hpp"
#include "scene_builders.hpp"

namespace granflow {
namespace {

// Bitwise equality of two double arrays (NaN, -0 and all), with the first
// differing index in the message.
::testing::AssertionResult same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size())
    return ::testing::AssertionFailure() << "sizes " << a.size() << " and " << b.size();
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::memcmp(&a[i], &b[i], sizeof(double)) != 0)
      return ::testing::AssertionFailure() << "first difference at " << i << ": " << a[i] << " vs "
                                           << b[i] << " (of " << a.size() << ")";
  return ::testing::AssertionSuccess();
}

std::vector<double> flat(const std::vector<Vec3>& v) {
  std::vector<double> out;
  for (const Vec3& p : v) out.insert(out.end(), {p.x(), p.y(), p.z()});
  return out;
}

// Every grain array, the clock and each term's history, bit for bit; returns
// the history entries compared (so a test can see it compared something).
std::size_t expect_same_world(const Simulation& a, const Simulation& b) {
  EXPECT_EQ(a.step_index(), b.step_index());
  EXPECT_TRUE(same_bits({a.time()}, {b.time()})) << "time";
  const Grains &ga = a.grains(), &gb = b.grains();
  EXPECT_EQ(ga.id, gb.id) << "grain order differs";
  EXPECT_EQ(ga.species, gb.species);
  EXPECT_TRUE(same_bits(ga.x, gb.x)) << "x";
  EXPECT_TRUE(same_bits(ga.y, gb.y)) << "y";
  EXPECT_TRUE(same_bits(ga.z, gb.z)) << "z";
  EXPECT_TRUE(same_bits(ga.vx, gb.vx)) << "vx";
  EXPECT_TRUE(same_bits(ga.vy, gb.vy)) << "vy";
  EXPECT_TRUE(same_bits(ga.vz, gb.vz)) << "vz";
  EXPECT_TRUE(same_bits(ga.wx, gb.wx)) << "wx";
  EXPECT_TRUE(same_bits(ga.wy, gb.wy)) << "wy";
  EXPECT_TRUE(same_bits(ga.wz, gb.wz)) << "wz";
  EXPECT_TRUE(same_bits(ga.fx, gb.fx)) << "fx";
  EXPECT_TRUE(same_bits(ga.ty, gb.ty)) << "ty";
  EXPECT_EQ(a.neighbor_rebuilds(), b.neighbor_rebuilds());
  EXPECT_EQ(a.neighbor_search().wrap_counts(), b.neighbor_search().wrap_counts());
  std::size_t entries = 0;
  EXPECT_EQ(a.terms().size(), b.terms().size());
  for (std::size_t t = 0; t < std::min(a.terms().size(), b.terms().size()); ++t) {
    HistoryStash ha, hb;
    a.terms()[t]->export_history(ga, ha);
    b.terms()[t]->export_history(gb, hb);
    EXPECT_EQ(ha.keys_a(), hb.keys_a()) << a.terms()[t]->name();
    EXPECT_EQ(ha.keys_b(), hb.keys_b()) << a.terms()[t]->name();
    EXPECT_TRUE(same_bits(flat(ha.values()), flat(hb.values()))) << a.terms()[t]->name();
    EXPECT_EQ(a.terms()[t]->list_size(), b.terms()[t]->list_size()) << a.terms()[t]->name();
    entries += ha.size();
  }
  return entries;
}

// A frictional bidisperse packing under gravity in a box with walls on x and
// y, periodic in z: grains fall, collide, rest on each other and the floor.
Scene packing() {
  Scene s;
  s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(8, 12, 3);
  s.box.periodic = {false, false, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},
             {"right", Vec3(8, 0, 0), Vec3(-1, 0, 0)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  LinearSpringDashpot law;
  law.k_n = 2000, law.gamma_n = 20, law.mu = 0.5;
  s.contacts.default_law = law;
  RandomFill fill;
  fill.lo = Vec3(0, 0, 0), fill.hi = Vec3(8, 12, 3);
  fill.counts = {{"large", 120}, {"small", 120}};
  fill.seed = 7;
  s.fills = {fill};
  s.run.time_step = 1e-3;
  return s;
}

// A small channel with one insert, quick to settle (the criterion is met at
// the first check once no grain is above the channel height less one d).
Scene small_channel() {
  Scene s;
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  LinearSpringDashpot law;
  law.k_n = 2000, law.gamma_n = 20, law.mu = 0.5;
  s.contacts.default_law = law;
  ChannelSpec c;
  c.width = 10, c.height = 16, c.depth = 3, c.slot_width = 3;
  c.counts = {{"large", 150}, {"small", 150}};
  c.seed = 5;
  c.settle_kinetic_energy = 1e6;
  c.settle_check_interval = 0.5;
  Insert ins;
  ins.x = 5, ins.height = 6, ins.diameter = 3;
  c.inserts = {ins};
  s.channel = c;
  s.run.time_step = 1e-3;
  return s;
}

// The protocol up to the flow: settled, the insert placed, the slot open.
void settle_insert_open(ChannelProtocol& p) {
  p.settle();
  ASSERT_GT(p.place_inserts(), 0u);
  p.open();
}

TEST(Checkpoint, PackingRestoredContinuesBitForBit) {
  const Scene scene = packing();
  Simulation a(scene);
  a.advance(1500);  // falling and colliding: contacts with history
  StateWriter w;
  a.save_state(w);
  const Grains before = a.grains();
  a.advance(2000);
  Simulation b(scene);
  StateReader r(w.bytes(), "state");
  b.restore_state(r);
  EXPECT_EQ(b.step_index(), 1500);
  b.advance(2000);
  const std::size_t entries = expect_same_world(a, b);
  EXPECT_GT(entries, 100u) << "the packing should hold many contacts with history";
  EXPECT_GT(a.neighbor_rebuilds(), 10) << "the continuation should rebuild the lists";
  // The continuation moved the grains (the comparison is not of a still world).
  EXPECT_FALSE(same_bits(before.y, a.grains().y));
}

// Saved at a step that rebuilt the lists (as a SIGTERM checkpoint is), the
// save needs no rebuild: the saving run equals one that never saved, and the
// restored run equals both.
TEST(Checkpoint, SavedWhereTheListsAreFreshChangesNothing) {
  const Scene scene = packing();
  Simulation a(scene), b(scene);
  a.advance(1500);
  b.advance(1500);
  while (!b.lists_fresh()) b.step();
  const std::int64_t saved_at = b.step_index();
  EXPECT_LT(saved_at, 1500 + 500) << "the lists should rebuild within a few hundred steps";
  const long rebuilds = b.neighbor_rebuilds();
  StateWriter w;
  b.save_state(w);
  EXPECT_EQ(b.neighbor_rebuilds(), rebuilds) << "no rebuild of its own";
  a.advance(saved_at - 1500 + 2000);
  b.advance(2000);
  expect_same_world(a, b);
  Simulation c(scene);
  StateReader r(w.bytes(), "state");
  c.restore_state(r);
  c.advance(2000);
  EXPECT_GT(expect_same_world(a, c), 100u);
}

// Two threads (enough grains for threads_for to give them): the force sums
// go through per-thread buffers; the same thread count restores bit for bit.
TEST(Checkpoint, PackingOnTwoThreadsRestoredContinuesBitForBit) {
  Scene scene = packing();
  scene.box.hi = Vec3(48, 16, 6);
  scene.walls[1].point = Vec3(48, 0, 0);
  scene.fills[0].hi = Vec3(48, 16, 6);
  scene.fills[0].counts = {{"large", 2000}, {"small", 2000}};
  const int saved = omp_get_max_threads();
  omp_set_num_threads(2);
  Simulation a(scene);
  ASSERT_EQ(threads_for(a.grains().size()), 2);
  a.advance(1000);  // the bottom layer has landed
  StateWriter w;
  a.save_state(w);
  a.advance(200);
  Simulation b(scene);
  StateReader r(w.bytes(), "state");
  b.restore_state(r);
  b.advance(200);
  omp_set_num_threads(saved);
  EXPECT_GT(expect_same_world(a, b), 100u);
}

TEST(Checkpoint, ChannelAfterTheSlotOpenedRestoredContinuesBitForBit) {
  const Scene scene = small_channel();
  Simulation a(scene);
  ChannelProtocol pa(a);
  ASSERT_NO_FATAL_FAILURE(settle_insert_open(pa));
  a.advance(3000);  // grains leave through the slot and re-enter at the top
  StateWriter sw, cw;
  a.save_state(sw);
  pa.save_state(cw);
  const long discharged_at_save = pa.discharged();
  a.advance(3000);

  Simulation b(scene);
  ChannelProtocol pb(b);
  StateReader sr(sw.bytes(), "SIM"), cr(cw.bytes(), "CHAN");
  b.restore_state(sr);
  pb.restore_state(cr);
  EXPECT_EQ(pb.phase(), ChannelPhase::flowing);
  EXPECT_TRUE(pb.inserts_placed());
  EXPECT_EQ(pb.discharged(), discharged_at_save);
  EXPECT_EQ(b.grains().size(), a.grains().size());
  EXPECT_EQ(b.box().periodic, a.box().periodic);
  b.advance(3000);
  const std::size_t entries = expect_same_world(a, b);
  // How many contacts carry history after 6000 steps of this chaotic flow
  // moves with the last bits of the force sums (code generation, FMA
  // contraction): 95 to 110 seen; what matters is that there are many.
  EXPECT_GT(entries, 50u);
  EXPECT_GT(pa.discharged(), discharged_at_save) << "grains should discharge meanwhile";
  EXPECT_EQ(pa.discharged(), pb.discharged());
  EXPECT_EQ(std::memcmp(&a.neighbor_search().wrap_masses(), &b.neighbor_search().wrap_masses(),
                        sizeof(a.neighbor_search().wrap_masses())),
            0);
  ASSERT_EQ(a.terms().size(), 4u) << "grain-grain, walls, plate, insert";
}

// A world released (a rank's whole set while a run over ranks steps it) keeps
// its clock, box, bodies added and counters, holds no grain, and restored from
// the state of the world it was goes on as that one does, bit for bit.
TEST(Checkpoint, ReleasedThenRestoredContinuesBitForBit) {
  const Scene scene = small_channel();
  Simulation a(scene);
  ChannelProtocol pa(a);
  ASSERT_NO_FATAL_FAILURE(settle_insert_open(pa));
  a.advance(2000);
  ASSERT_EQ(a.terms().size(), 4u) << "grain-grain, walls, plate, insert";
  StateWriter sw;
  a.save_state(sw);

  Simulation b(scene);
  ChannelProtocol pb(b);
  ASSERT_NO_FATAL_FAILURE(settle_insert_open(pb));
  b.advance(1000);  // another state, then released
  const auto wraps = b.neighbor_search().wrap_counts();
  const Box box = b.box();
  b.release();
  EXPECT_EQ(b.grains().size(), 0u);
  EXPECT_EQ(b.step_index(), 1000);
  EXPECT_EQ(b.box().periodic, box.periodic);
  EXPECT_EQ(b.neighbor_search().wrap_counts(), wraps) << "the counters are the world's";
  ASSERT_EQ(b.terms().size(), 4u) << "the insert's term built again";
  for (const auto& t : b.terms()) EXPECT_EQ(t->list_size(), 0u) << t->name();

  StateReader sr(sw.bytes(), "SIM");
  b.restore_state(sr);
  a.advance(2000);
  b.advance(2000);
  EXPECT_GT(expect_same_world(a, b), 50u);
}

// A world the scene builds without placing its grains (the ranks of a run
// over MPI but the one that fills): the range, the time step's report and
// the grains it would place are the scene's, it holds no grain, and a state
// of the scene's world restored into it (the insert added on the way) goes on
// bit for bit as the world it came from.
TEST(Checkpoint, WorldWithoutGrainsTakesTheScenesStateAndContinuesBitForBit) {
  const Scene scene = small_channel();
  Simulation a(scene);
  Simulation b(scene, Simulation::WithoutGrains{});
  EXPECT_EQ(b.grains().size(), 0u);
  EXPECT_EQ(b.neighbor_search().range(), a.neighbor_search().range());
  EXPECT_EQ(b.neighbor_search().skin(), a.neighbor_search().skin());
  const TimeStepReport& ta = a.time_step_report();
  const TimeStepReport& tb = b.time_step_report();
  ASSERT_EQ(tb.pairs.size(), ta.pairs.size());
  EXPECT_EQ(tb.shortest, ta.shortest);
  EXPECT_EQ(tb.dt_max(), ta.dt_max());
  for (std::size_t k = 0; k < ta.pairs.size(); ++k) {
    EXPECT_EQ(tb.pairs[k].a, ta.pairs[k].a);
    EXPECT_EQ(tb.pairs[k].b, ta.pairs[k].b);
    EXPECT_EQ(tb.pairs[k].t_limit, ta.pairs[k].t_limit) << tb.pairs[k].a << "-" << tb.pairs[k].b;
  }
  EXPECT_EQ(b.term_names(), a.term_names());
  ChannelProtocol pa(a);
  ASSERT_NO_FATAL_FAILURE(settle_insert_open(pa));
  a.advance(500);
  StateWriter sw;
  a.save_state(sw);
  StateReader sr(sw.bytes(), "SIM");
  b.restore_state(sr);
  EXPECT_EQ(b.grains().size(), a.grains().size());
  a.advance(2000);
  b.advance(2000);
  EXPECT_GT(expect_same_world(a, b), 50u);
}

// Saved while settling (slot closed, no insert yet): the restored run goes on
// to place the insert and open the slot exactly as the original.
TEST(Checkpoint, ChannelWhileSettlingRestoredThenOpened) {
  Scene scene = small_channel();
  scene.channel->settle_kinetic_energy = 1e-3;  // settles for real, over many checks
  Simulation a(scene);
  ChannelProtocol pa(a);
  a.advance(2 * pa.settle_check_steps());
  StateWriter sw, cw;
  a.save_state(sw);
  pa.save_state(cw);
  auto finish = [](Simulation& sim, ChannelProtocol& p) {
    SettleReport rep;
    int checks = 0;
    do {
      sim.advance(p.settle_check_steps());
      ++checks;
    } while (!p.settle_check(rep) && checks < 4);
    p.place_inserts();
    p.open();
    sim.advance(1000);
    return rep;
  };
  const SettleReport ra = finish(a, pa);
  Simulation b(scene);
  ChannelProtocol pb(b);
  StateReader sr(sw.bytes(), "SIM"), cr(cw.bytes(), "CHAN");
  b.restore_state(sr);
  pb.restore_state(cr);
  EXPECT_EQ(pb.phase(), ChannelPhase::settling);
  const SettleReport rb = finish(b, pb);
  EXPECT_EQ(ra.kinetic_per_grain, rb.kinetic_per_grain);
  expect_same_world(a, b);
}

// Saved after the roof closed (the box periodic in y with height H, slot
// still closed): the restored world has the roof too, and settles, places the
// insert and opens the slot as the original.
TEST(Checkpoint, ChannelAfterTheRoofClosedRestored) {
  Scene scene = small_channel();
  scene.channel->settle_kinetic_energy = 1e-3;
  Simulation a(scene);
  ChannelProtocol pa(a);
  SettleReport first;
  a.advance(pa.settle_check_steps());
  ASSERT_FALSE(pa.settle_check(first));
  ASSERT_TRUE(pa.covered()) << "the fill of this scene starts below H - d";
  a.advance(pa.settle_check_steps() / 2);
  StateWriter sw, cw;
  a.save_state(sw);
  pa.save_state(cw);
  Simulation b(scene);
  ChannelProtocol pb(b);
  ASSERT_FALSE(pb.covered());
  StateReader sr(sw.bytes(), "SIM"), cr(cw.bytes(), "CHAN");
  b.restore_state(sr);
  pb.restore_state(cr);
  EXPECT_TRUE(pb.covered());
  EXPECT_EQ(b.box().hi.y(), scene.channel->height);
  for (auto* run : {&a, &b}) {
    ChannelProtocol& p = run == &a ? pa : pb;
    run->advance(p.settle_check_steps() - p.settle_check_steps() / 2);
    SettleReport rep;
    p.settle_check(rep);
    p.place_inserts();
    p.open();
    run->advance(500);
  }
  expect_same_world(a, b);
}

// The grain sort at a rebuild is deterministic and idempotent: a rebuild at
// the positions that a sorting rebuild left keeps the order and the lists.
TEST(Checkpoint, SortAtRebuildIsIdempotent) {
  Scene scene = packing();
  scene.run.sort_every_rebuilds = 1;  // every rebuild sorts
  Simulation a(scene);
  a.advance(800);
  a.rebuild_neighbors();
  const std::vector<std::int64_t> order = a.grains().id;
  std::vector<std::pair<std::int64_t, std::int64_t>> pairs1, pairs2;
  a.terms()[0]->list_pairs(a.grains(), pairs1);
  a.rebuild_neighbors();
  a.terms()[0]->list_pairs(a.grains(), pairs2);
  EXPECT_EQ(a.grains().id, order);
  EXPECT_EQ(pairs1, pairs2);
  // ... and the sort did reorder grains at some rebuild (it is not a no-op).
  std::vector<std::int64_t> identity(order.size());
  for (std::size_t k = 0; k < identity.size(); ++k) identity[k] = static_cast<std::int64_t>(k);
  EXPECT_NE(order, identity);
}

TEST(Checkpoint, FieldAveragerRestoresItsPartialWindow) {
  const Scene scene = small_channel();
  Simulation sim(scene);
  const measure::BinGrid grid = measure::make_bin_grid(sim.box(), 2.0);
  measure::FieldSampler sampler(grid, measure::SpeciesClasses::by_diameter(scene.species), 3.0);
  measure::FieldAverager a(grid);
  a.add(sampler.sample(sim.grains(), 0.0));
  sim.advance(200);
  a.add(sampler.sample(sim.grains(), 0.2));
  StateWriter w;
  a.save_state(w);
  measure::FieldAverager b(grid);
  StateReader r(w.bytes(), "MEAS");
  b.restore_state(r);
  sim.advance(200);
  a.add(sampler.sample(sim.grains(), 0.4));
  b.add(sampler.sample(sim.grains(), 0.4));
  const measure::FieldAverage ma = a.average(), mb = b.average();
  EXPECT_EQ(mb.samples, 3u);
  for (std::size_t f = 0; f < measure::kFieldCount; ++f) {
    EXPECT_TRUE(same_bits(ma.mean[f], mb.mean[f])) << f;
    EXPECT_TRUE(same_bits(ma.sem[f], mb.sem[f])) << f;
  }
  // Another grid is refused.
  measure::FieldAverager c(measure::make_bin_grid(sim.box(), 1.0));
  StateReader r2(w.bytes(), "MEAS");
  EXPECT_THROW(c.restore_state(r2), StateError);
}

TEST(Checkpoint, FieldAveragerStateNamesItsFields) {
  // The averages are saved field by field under the field's name: a state
  // written by an engine that measured other fields (here by hand: one
  // without wz, one with a field this engine lacks) is refused naming the
  // field; the same state with this engine's fields restores.
  const measure::BinGrid grid = measure::make_bin_grid(Box{{0, 0, 0}, {4, 4, 1}, {}}, 2.0);
  const std::size_t nb = grid.size();
  auto state_with = [&](const std::vector<std::string>& names) {
    StateWriter s;
    s.u64(static_cast<std::uint64_t>(grid.nx)), s.u64(static_cast<std::uint64_t>(grid.ny));
    s.f64(grid.x0), s.f64(grid.x1), s.f64(grid.y0), s.f64(grid.y1);
    s.u64(1), s.f64(0.5), s.f64(0.5);
    s.u64(names.size());
    for (const std::string& name : names) {
      s.str(name);
      s.array(std::vector<std::int64_t>(nb, 1));
      s.array(std::vector<double>(nb, 0.25));
      s.array(std::vector<double>(nb, 0.0));
    }
    return s.take();
  };
  std::vector<std::string> ours;
  for (const measure::Field f : measure::kAllFields) ours.emplace_back(measure::field_name(f));
  auto refusal = [&](const std::vector<std::string>& names) -> std::string {
    const std::string bytes = state_with(names);
    StateReader r(bytes, "MEAS");
    measure::FieldAverager a(grid);
    try {
      a.restore_state(r);
    } catch (const StateError& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_EQ(refusal(ours), "");
  {
    const std::string bytes = state_with(ours);
    StateReader r(bytes, "MEAS");
    measure::FieldAverager a(grid);
    a.restore_state(r);
    EXPECT_EQ(a.average().mean[static_cast<std::size_t>(measure::Field::wz)][0], 0.25);
  }
  std::vector<std::string> without_wz(ours.begin(), ours.end() - 1);
  ASSERT_EQ(ours.back(), "wz");
  EXPECT_NE(refusal(without_wz).find("lack field 'wz'"), std::string::npos) << refusal(without_wz);
  std::vector<std::string> with_extra = ours;
  with_extra.emplace_back("pressure");
  EXPECT_NE(refusal(with_extra).find("field 'pressure'"), std::string::npos) << refusal(with_extra);
}

TEST(Checkpoint, StateOfAnotherSceneOrTruncatedIsRefused) {
  Scene scene = packing();
  Simulation a(scene);
  a.advance(100);
  StateWriter w;
  a.save_state(w);
  // Truncated anywhere: a StateError, never a crash or a half-restored world.
  for (const std::size_t keep :
       {std::size_t{0}, std::size_t{10}, w.bytes().size() / 2, w.bytes().size() - 1}) {
    Simulation b(scene);
    StateReader r(std::string_view(w.bytes()).substr(0, keep), "state");
    EXPECT_THROW(b.restore_state(r), StateError) << "kept " << keep << " bytes";
  }
  // Another time step.
  Scene other = scene;
  other.run.time_step = 5e-4;
  Simulation c(other);
  StateReader r(w.bytes(), "state");
  try {
    c.restore_state(r);
    ADD_FAILURE() << "a state of another time step was accepted";
  } catch (const StateError& e) {
    EXPECT_NE(std::string(e.what()).find("time step"), std::string::npos) << e.what();
  }
}

class CheckpointFile : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = (std::filesystem::temp_directory_path() /
             ("granflow_ckpt_" + std::to_string(::getpid()) + ".ckpt"))
                .string();
  }
  void TearDown() override { std::filesystem::remove(path_); }
  std::string read() const {
    std::ifstream in(path_, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }
  void write(const std::string& bytes) const {
    std::ofstream(path_, std::ios::binary | std::ios::trunc) << bytes;
  }
  std::string error() const {
    try {
      read_checkpoint_file(path_);
    } catch (const StateError& e) {
      return e.what();
    }
    return "";
  }
  std::string path_;
};

TEST_F(CheckpointFile, RoundTripsAndRefusesDamage) {
  const CheckpointSections sections = {{"SIM ", std::string(1000, 'x')}, {"META", "abc"}};
  const std::uint64_t bytes = write_checkpoint_file(path_, sections);
  EXPECT_EQ(bytes, std::filesystem::file_size(path_));
  EXPECT_FALSE(std::filesystem::exists(path_ + ".tmp"));
  EXPECT_EQ(read_checkpoint_file(path_), sections);
  const std::string good = read();

  std::string flipped = good;
  flipped[500] ^= 0x40;
  write(flipped);
  EXPECT_NE(error().find("corrupt"), std::string::npos) << error();

  write(good.substr(0, good.size() - 7));
  EXPECT_NE(error().find("truncated"), std::string::npos) << error();

  write(good.substr(0, 20));
  EXPECT_NE(error().find("not a granflow checkpoint"), std::string::npos) << error();

  write("hello, this is not a checkpoint at all, but long enough");
  EXPECT_NE(error().find("not a granflow checkpoint"), std::string::npos) << error();

  std::string version = good;
  version[8] = 9;
  write(version);
  EXPECT_NE(error().find("version 9"), std::string::npos) << error();

  std::filesystem::remove(path_);
  EXPECT_NE(error().find("cannot be opened"), std::string::npos) << error();
}

// The output file cut back to a checkpoint's layout and written on equals,
// dataset for dataset and attribute for attribute, the file written straight
// through; the frames, field frames, windows and attributes written after
// the layout was taken are gone before they are written again.
TEST_F(CheckpointFile, OutputFileCutBackAndWrittenOnEqualsStraightThrough) {
  const Scene scene = packing();
  Simulation sim(scene);
  const measure::BinGrid grid = measure::make_bin_grid(sim.box(), 2.0);
  measure::FieldSampler sampler(grid, measure::SpeciesClasses::by_diameter(scene.species), 3.0);
  std::vector<Grains> states;
  for (int k = 0; k < 7; ++k) {
    states.push_back(sim.grains());
    sim.advance(100);
  }
  // Frame k: grains, observables, fields; a window ends at frames 2 and 5;
  // the fit-like attributes at the end.
  // A writer with the measurements' outputs beside it.
  struct Out {
    H5mdWriter& w;
    measure::FieldsOutput fields;
    measure::AveragesOutput averages;
  };
  auto write = [&](Out& o, measure::FieldAverager& avg, int from, int to) {
    H5mdWriter& w = o.w;
    for (int k = from; k < to; ++k) {
      const Grains& g = states[static_cast<std::size_t>(k)];
      w.write_frame(100 * k, 0.1 * k, g, {{"a", 1.0 * k}, {"b", g.y[0]}});
      const measure::FieldSample& f = sampler.sample(g, 0.1 * k);
      o.fields.write(w, 100 * k, 0.1 * k, f);
      avg.add(f);
      if (k == 2 || k == 5) {
        o.averages.write(w, avg.average());
        avg.reset();
      }
    }
  };
  auto finish = [](H5mdWriter& w, const std::string& which) {
    w.set_observable_attributes("a", {{{"fit_a", 1.5}}, {{"fit_model", which}}});
  };
  const std::string straight = path_ + ".straight.h5", resumed = path_ + ".resumed.h5";
  {
    H5mdWriter w(straight, sim.box(), "{}", {.xdmf = true, .lock_file = false});
    Out o{w, {sim.box(), grid}, {sim.box(), grid}};
    measure::FieldAverager avg(grid);
    write(o, avg, 0, 7);
    finish(w, "b (1 - exp(-a t))");
  }
  H5mdLayout layout;
  std::string averager;
  {
    H5mdWriter w(resumed, sim.box(), "{}", {.xdmf = true, .lock_file = false});
    Out o{w, {sim.box(), grid}, {sim.box(), grid}};
    measure::FieldAverager avg(grid);
    write(o, avg, 0, 4);  // a checkpoint after frame 3: window 0 written, frame 3 in the next
    layout = w.layout();
    StateWriter sw;
    avg.save_state(sw);
    averager = sw.take();
    write(o, avg, 4, 7);  // then the run goes on, and dies after finishing
    finish(w, "another model");
    w.set_observable_attributes("b", {{{"stray", 1.0}}, {}});
  }
  {
    auto w = H5mdWriter::reopen(resumed, layout, {.xdmf = true, .lock_file = false});
    Out o{*w, {sim.box(), grid}, {sim.box(), grid}};
    o.fields.open(*w);
    o.averages.open(*w);
    EXPECT_EQ(w->frames(), 4);
    EXPECT_EQ(o.fields.frames(), 4);
    EXPECT_EQ(o.averages.windows(), 1);
    measure::FieldAverager avg(grid);
    StateReader sr(averager, "MEAS");
    avg.restore_state(sr);
    write(o, avg, 4, 7);
    finish(*w, "b (1 - exp(-a t))");
  }
  const auto a = testing::dump_h5(straight), b = testing::dump_h5(resumed);
  EXPECT_GT(a.size(), 100u);
  const std::vector<std::string> diff = testing::differences(a, b);
  EXPECT_TRUE(diff.empty()) << diff.size() << " differences, the first " << diff.front();
  // The sidecars list the same frames.
  auto text = [](const std::string& p) {
    std::ifstream in(p);
    std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    for (std::size_t at; (at = s.find(".resumed.h5")) != std::string::npos;)
      s.replace(at, 11, ".straight.h5");
    return s;
  };
  EXPECT_EQ(text(xdmf::sidecar_path(straight)), text(xdmf::sidecar_path(resumed)));
  EXPECT_EQ(text(xdmf::sidecar_path(straight, ".average.xdmf")),
            text(xdmf::sidecar_path(resumed, ".average.xdmf")));
  for (const std::string& p : {straight, resumed})
    for (const char* suffix : {"", ".xdmf", ".average.xdmf"})
      std::filesystem::remove(suffix[0] ? xdmf::sidecar_path(p, suffix) : p);
}

// A layout the file cannot meet (it lists more rows than the file has) is
// refused with the dataset named.
TEST_F(CheckpointFile, OutputFileShorterThanTheLayoutIsRefused) {
  Simulation sim(packing());
  const std::string h5 = path_ + ".h5";
  H5mdLayout layout;
  {
    H5mdWriter w(h5, sim.box(), "{}", {.lock_file = false});
    w.write_frame(0, 0.0, sim.grains(), {{"a", 1.0}});
    layout = w.layout();
  }
  for (auto& o : layout.objects)
    if (o.path == "/observables/a/value") o.rows = 5;
  try {
    H5mdWriter::reopen(h5, layout, {.lock_file = false});
    ADD_FAILURE() << "reopened a file shorter than its layout";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/observables/a/value has 1 rows"), std::string::npos)
        << e.what();
  }
  std::filesystem::remove(h5);
}

}  // namespace
}  // namespace granflow
