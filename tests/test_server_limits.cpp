// Hostile requests against the server's request resolution (server/resolve.cpp),
// without a network: every number, string and list a request can carry that
// would overflow a cast, simulate nothing, or cost memory, CPU or disk out of
// proportion is refused at submit with the field it concerns, and the message
// quotes at most a prefix of the input. Each case is one of the findings of
// issue 19 (an independent client's probes), named in a comment.
#include <gtest/gtest.h>

#include <cstdint>
#include <optional>
#include <string>
#include <utility>

#include "config.hpp"
#include "granflow/scenefile.hpp"
#include "resolve.hpp"
#include "text.hpp"

using namespace granflow;
using namespace granflow::server;

namespace {

// The quick channel of the server tests: 60 grains, settled at once.
constexpr const char* kQuick = R"({"name": "quick", "gravity": {"y": -1},
 "species": [{"name": "large", "diameter": 1}, {"name": "small", "diameter": 0.5}],
 "contacts": {"default_law": {"linear": {"k_n": 2000, "gamma_n": 20, "mu": 0.5}}},
 "run": {"time_step": 0.001, "duration": 1.0, "output_interval": 0.1},
 "channel": {"width": 8, "height": 12, "depth": 3, "slot_width": 2,
   "counts": [{"species": "large", "count": "30"}, {"species": "small", "count": "30"}],
   "seed": "3", "settle_kinetic_energy": 1e6, "settle_check_interval": 0.01}})";

v1::SubmitJobRequest quick() {
  v1::SubmitJobRequest r;
  *r.mutable_scene() = parse_scene_json(kQuick);
  return r;
}

v1::SubmitJobRequest preset(double depth) {
  v1::SubmitJobRequest r;
  r.mutable_preset()->set_name("no-insert");
  r.mutable_preset()->set_depth(depth);
  return r;
}

// "s<i>", built by appending: GCC 12's -Wrestrict misfires on "s" + std::to_string(i).
std::string species_name(int i) { return std::string("s").append(std::to_string(i)); }

Config config() {
  Config c;
  c.threads_per_job = 2;
  return c;
}

// The refusal's problem (none when accepted) and message.
std::pair<std::optional<Problem>, std::string> outcome(const v1::SubmitJobRequest& r,
                                                 const Config& c = config()) {
  try {
    resolve(r, c);
  } catch (const ServerError& e) {
    return {e.kind(), e.what()};
  }
  return {std::nullopt, ""};
}

// The request is refused with `code` and a message that starts with `field`
// and stays short (no user input echoed whole).
void expect_refused(const v1::SubmitJobRequest& r, Problem code, const std::string& field,
                    const Config& c = config()) {
  const auto [got, message] = outcome(r, c);
  EXPECT_EQ(got, code) << message;
  EXPECT_EQ(message.rfind(field, 0), 0u) << "expected the field " << field << ": " << message;
  EXPECT_LT(message.size(), 1200u) << message.substr(0, 200);
}

TEST(Limits, TheQuickChannelIsAccepted) {
  EXPECT_FALSE(outcome(quick()).first) << outcome(quick()).second;
  EXPECT_FALSE(outcome(preset(5)).first);
}

TEST(Limits, NumbersThatWouldOverflowACast) {
  // run.duration 1e16 or 1e300 ("done: 10 steps"), run.time_step 1e-300.
  v1::SubmitJobRequest r = quick();
  r.mutable_scene()->mutable_run()->set_duration(1e16);
  expect_refused(r, Problem::invalid_argument, "scene.run.duration: ");
  r.mutable_scene()->mutable_run()->set_duration(1e300);
  expect_refused(r, Problem::invalid_argument, "scene.run.duration: ");
  r = quick();
  r.mutable_scene()->mutable_run()->set_time_step(1e-300);
  expect_refused(r, Problem::invalid_argument, "scene.run.duration: ");
  // Within the exact range but over the server's steps.
  r = quick();
  r.mutable_scene()->mutable_run()->set_duration(1e7);
  r.mutable_scene()->mutable_run()->set_output_interval(1e6);
  expect_refused(r, Problem::resource_exhausted, "scene: up to 1.00003e+10 steps");

  // A preset depth >= 1e18 (18446744073709551614 grains reported).
  expect_refused(preset(1e18), Problem::invalid_argument, "preset.depth: ");
  expect_refused(preset(1e6), Problem::resource_exhausted, "preset: 5e+09 grains");

  // Grain counts summing past 2^64.
  r = quick();
  auto* counts = r.mutable_scene()->mutable_channel()->mutable_counts();
  (*counts)[0].set_count(UINT64_MAX);
  (*counts)[1].set_count(UINT64_MAX);
  expect_refused(r, Problem::resource_exhausted, "scene: 3.68935e+19 grains");

  // output_interval 1e-300: a frame every step.
  r = quick();
  r.mutable_scene()->mutable_run()->set_output_interval(1e-300);
  expect_refused(r, Problem::invalid_argument, "scene.run.output_interval: ");

  // threads 2^31 (negative as an int) and 2^32 - 1.
  for (std::uint32_t t : {2147483648u, 4294967295u}) {
    r = quick();
    r.set_threads(t);
    expect_refused(r, Problem::invalid_argument, "threads: ");
  }
}

TEST(Limits, JobsThatSimulateNothing) {
  // An empty Scene {}: 0 grains, SUCCEEDED.
  v1::SubmitJobRequest r;
  r.mutable_scene();
  expect_refused(r, Problem::invalid_argument, "scene: the scene holds no grain");
  // A duration shorter than one step.
  r = quick();
  r.mutable_scene()->mutable_run()->set_duration(1e-4);
  r.mutable_scene()->mutable_run()->set_output_interval(0.1);
  expect_refused(r, Problem::invalid_argument, "scene.run.duration: ");
  // An averaging window that holds no frame.
  r = quick();
  r.mutable_measure()->set_average_window(0.01);
  expect_refused(r, Problem::invalid_argument, "measure.average_window: ");
}

TEST(Limits, MemoryAndDiskFromTheRealChannel) {
  // measure.bin_size 0.0003 on a small channel (the estimate sized the unit
  // box; the engine reached 5 GB in 20 s).
  v1::SubmitJobRequest r = quick();
  r.mutable_measure()->set_bin_size(0.0003);
  expect_refused(r, Problem::resource_exhausted, "measure.bin_size: 0.0003 makes");
  // Bins under the cap, but a file over the server's output limit.
  r = quick();
  r.mutable_measure()->set_bin_size(0.01);
  Config c = config();
  c.max_output_bytes = 100 << 20;
  expect_refused(r, Problem::resource_exhausted, "scene: the result file would be", c);
  // The memory estimate against --max-memory-bytes.
  c = config();
  c.max_memory_bytes = 512LL << 20;
  expect_refused(preset(20), Problem::resource_exhausted, "preset: the engine would need", c);
  const ResolvedJob job = resolve(preset(5), config());
  EXPECT_GT(job.memory_estimate, 25000LL * 3000);  // measured: ~3 kB per grain
  EXPECT_LT(job.memory_estimate, 1LL << 30);
}

TEST(Limits, ChecksThatRanOnlyAfterQueueing) {
  // A time step over the guard's limit (k_n 1e300, diameter 1e-300): accepted,
  // queued, then failed. Now refused at submit, naming the time step.
  v1::SubmitJobRequest r = quick();
  r.mutable_scene()->mutable_contacts()->mutable_default_law()->mutable_linear()->set_k_n(1e300);
  expect_refused(r, Problem::invalid_argument, "scene.run.time_step: ");
  r = quick();
  r.mutable_scene()->mutable_species(1)->set_diameter(1e-300);
  const auto [code, message] = outcome(r);
  EXPECT_EQ(code, Problem::invalid_argument) << message;
  EXPECT_EQ(message.rfind("scene.", 0), 0u) << message;
  // A preset's guard error is under preset.
  v1::SubmitJobRequest p = preset(5);
  p.mutable_preset()->set_output_interval(1e-9);
  expect_refused(p, Problem::invalid_argument, "preset (scene.run.output_interval): ");
}

TEST(Limits, ManySpeciesAreRefusedInLinearTime) {
  // 20,000 species in a 400 KB request: 20 CPU-s of quadratic validation.
  v1::SubmitJobRequest r = quick();
  for (int i = 0; i < 20000; ++i) {
    auto* s = r.mutable_scene()->add_species();
    s->set_name(species_name(i));
    s->set_diameter(0.5);
  }
  expect_refused(r, Problem::invalid_argument, "scene.species: 20002 species; at most 256");
  // Duplicate names among many are found by a hash lookup, not pairwise.
  r = quick();
  for (int i = 0; i < 250; ++i) {
    auto* s = r.mutable_scene()->add_species();
    s->set_name(i == 249 ? std::string("large") : species_name(i));
    s->set_diameter(0.5);
  }
  expect_refused(r, Problem::invalid_argument, "scene.species[251].name: \"large\" is taken");
}

TEST(Limits, BoundedText) {
  // Labels up to ~4 MiB were stored twice per job and logged whole.
  v1::SubmitJobRequest r = quick();
  r.set_label(std::string(4 << 20, 'x'));
  expect_refused(r, Problem::invalid_argument, "label: 4194304 bytes; at most 256");
  // A label with a newline forged a log line; ANSI escapes and NUL passed too.
  for (const std::string& bad : {std::string("ok\n[info] job j1 succeeded"), std::string("\x1b[2J"),
                                std::string("a\0b", 3)}) {
    r = quick();
    r.set_label(bad);
    expect_refused(r, Problem::invalid_argument, "label: ");
  }
  r = quick();
  r.set_request_id(std::string(8192, 'r'));
  expect_refused(r, Problem::invalid_argument, "request_id: 8192 bytes; at most 128");
  r = quick();
  r.mutable_scene()->set_name(std::string(10000, 'n'));
  expect_refused(r, Problem::invalid_argument, "scene.name: 10000 bytes");
  r = quick();
  r.mutable_scene()->mutable_species(0)->set_name(std::string(100, 's'));
  expect_refused(r, Problem::invalid_argument, "scene.species[0].name: 100 bytes");
  // 100,000 snapshot fields made the engine's exec fail with no reason.
  r = quick();
  for (int i = 0; i < 100000; ++i) r.add_snapshot_fields("ux");
  expect_refused(r, Problem::invalid_argument, "snapshot_fields: 100000 entries; at most 64");
  // An unknown field of 60 bytes is quoted by its prefix; duplicates are sent once.
  r = quick();
  r.add_snapshot_fields(std::string(60, 'z'));
  const auto [code, message] = outcome(r);
  EXPECT_EQ(code, Problem::invalid_argument);
  EXPECT_NE(message.find(std::string(60, 'z')), std::string::npos) << message;
  r = quick();
  for (const char* f : {"ux", "uy", "ux", "ux"}) r.add_snapshot_fields(f);
  const ResolvedJob job = resolve(r, config());
  ASSERT_GE(job.engine_flags.size(), 2u);
  EXPECT_EQ(job.engine_flags.back(), "ux,uy");
}

// The request's MeasureSpec fills the scene's measure section: into an absent
// one it comes with every measurement (what absent meant), and it is refused,
// naming the request's field, where the scene has no such measurement or sets
// the value itself. Snapshots need the fields measured.
TEST(Limits, MeasureSpecFillsTheScenesMeasureSection) {
  v1::SubmitJobRequest r = quick();
  r.mutable_measure()->set_bin_size(4);
  r.mutable_measure()->set_average_window(0.5);
  const Scene filled = scene_from_json(resolve(r, config()).scene_json);
  ASSERT_TRUE(filled.measure);
  const MeasureSpec& m = *filled.measure;
  ASSERT_TRUE(m.fields && m.averages && m.exit);
  EXPECT_TRUE(m.free_surface && m.escapes && m.bed);
  EXPECT_EQ(m.fields->bin_size, 4);
  EXPECT_EQ(m.averages->window, 0.5);
  EXPECT_FALSE(scene_from_json(resolve(quick(), config()).scene_json).measure);

  const auto with_measure = [](const char* json) {
    v1::SubmitJobRequest q = quick();
    v1::Scene extra = parse_scene_json(std::string(R"({"measure": )") + json + "}");
    *q.mutable_scene()->mutable_measure() = extra.measure();
    return q;
  };
  r = with_measure(R"({"exit": {}})");
  r.mutable_measure()->set_bin_size(4);
  expect_refused(r, Problem::invalid_argument,
                 "measure.bin_size: the scene's measure section has no fields to bin");
  r = with_measure(R"({"fields": {"bin_size": 2}})");
  r.mutable_measure()->set_bin_size(4);
  expect_refused(r, Problem::invalid_argument,
                 "measure.bin_size: the scene sets measure.fields.bin_size too");
  r = with_measure(R"({"fields": {}})");
  r.mutable_measure()->set_average_window(1);
  expect_refused(r, Problem::invalid_argument,
                 "measure.average_window: the scene's measure section has no averages");
  r = with_measure(R"({"exit": {}})");
  r.add_snapshot_fields("ux");
  expect_refused(r, Problem::invalid_argument,
                 "snapshot_fields: the scene's measure section has no fields");
  // The scene's own bin size: over the server's cap on bins, and over the
  // engine's (a scene no engine runs).
  r = with_measure(R"({"fields": {"bin_size": 0.005}})");
  expect_refused(r, Problem::resource_exhausted,
                 "scene.measure.fields.bin_size: 0.005 makes 3.84e+06 bins");
  r = with_measure(R"({"fields": {"bin_size": 0.001}})");
  expect_refused(r, Problem::invalid_argument,
                 "scene.measure.fields.bin_size: 0.001 makes 9.6e+07 bins of the channel's 8 x 12; "
                 "at most 1e+07");
}

TEST(Limits, PrintableEscapesAndCuts) {
  EXPECT_EQ(printable("a\nb\x1b[2J"), "a\\nb\\x1b[2J");
  EXPECT_EQ(printable(std::string("a\0b", 3)), "a\\x00b");
  EXPECT_EQ(printable(std::string(100, 'x'), 10), "xxxxxxxxxx... (100 bytes)");
  EXPECT_EQ(printable("plain"), "plain");
  // What ends a line beyond ASCII is escaped too: U+2028, U+2029 and the C1
  // controls (U+0085 NEL); other UTF-8 stays; bytes that are no UTF-8 are
  // escaped, as is a sequence the bound cuts short.
  EXPECT_EQ(printable("a\u2028b\u2029c"), "a\\u2028b\\u2029c");
  EXPECT_EQ(printable("x\u0085y\u009bz"), "x\\u0085y\\u009bz");
  EXPECT_EQ(printable("gr\u00e4n \u2013 \u6d41"), "gr\u00e4n \u2013 \u6d41");
  EXPECT_EQ(printable("a\xff\xc3"), "a\\xff\\xc3");
  EXPECT_EQ(printable("\xed\xa0\x80"), "\\xed\\xa0\\x80");  // a surrogate: no UTF-8
  EXPECT_EQ(printable("\u00e4\u00e4", 3), "\u00e4\\xc3... (4 bytes)");
}

}  // namespace
