// What the client makes of the WatchJob and FetchResult streams
// (client/watch.hpp, client/fetch.hpp) and its exit codes (client/status.hpp):
// the exact --events lines, snapshots reassembled from parts in any order, the
// snapshot JSON read back, and downloads refused unless size and SHA-256 match.
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "fetch.hpp"
#include "status.hpp"
#include "watch.hpp"

namespace granflow::client {
namespace {

namespace fs = std::filesystem;

// A fresh directory under the system's temporary one, removed at the end.
class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() /
            ("granflow-client-test-" + std::to_string(::getpid()) + "-" + std::to_string(n_++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  const fs::path& path() const { return path_; }

 private:
  static inline int n_ = 0;
  fs::path path_;
};

std::string read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// ---- --events lines ----

TEST(ClientEvents, LinesAreExactlyTheDocumentedFormat) {
  v1::JobEvent job;
  job.set_sequence(1);
  job.mutable_job()->set_state(v1::RUNNING);
  job.mutable_job()->set_error("ignored in the line");
  EXPECT_EQ(event_line(job), "seq=1 kind=job state=RUNNING");

  v1::JobEvent progress;
  progress.set_sequence(2);
  progress.mutable_progress()->set_phase("flow");
  progress.mutable_progress()->set_step(123456);
  progress.mutable_progress()->set_time(0.1 + 0.2);  // 0.30000000000000004: exact, not rounded
  EXPECT_EQ(event_line(progress),
            "seq=2 kind=progress phase=flow step=123456 time=0.30000000000000004");

  v1::JobEvent snapshot;
  snapshot.set_sequence(18446744073709551615ull);
  v1::Snapshot* s = snapshot.mutable_snapshot();
  s->set_frame(7);
  s->set_part_index(1);
  s->set_part_count(3);
  v1::FieldPart* a = s->add_fields();
  a->set_name("u_x");
  a->set_row_begin(10);
  a->set_rows(5);
  v1::FieldPart* b = s->add_fields();
  b->set_name("large fraction");  // whitespace would split the line
  b->set_row_begin(0);
  b->set_rows(30);
  EXPECT_EQ(event_line(snapshot),
            "seq=18446744073709551615 kind=snapshot frame=7 part=1/3 fields=u_x,large_fraction "
            "rows=10:15,0:30");

  v1::JobEvent empty;
  empty.set_sequence(9);
  EXPECT_EQ(event_line(empty), "seq=9 kind=unknown");
}

// ---- progress ----

TEST(ClientProgress, FlowShowsPercentSettlingShowsEnergy) {
  v1::Progress flow;
  flow.set_phase("flow");
  flow.set_time(150);
  flow.set_end_time(600);
  flow.set_eta_seconds(3725);
  flow.set_particle_steps_per_second(3.21e7);
  flow.set_max_overlap_ratio(0.0123);
  ASSERT_TRUE(flow_fraction(flow).has_value());
  EXPECT_DOUBLE_EQ(*flow_fraction(flow), 0.25);
  const std::string bar = progress_bar(flow, 200);
  EXPECT_NE(bar.find("[######..................]"), std::string::npos) << bar;
  EXPECT_NE(bar.find(" 25.0%"), std::string::npos) << bar;
  EXPECT_NE(bar.find("ETA 1h02m"), std::string::npos) << bar;
  EXPECT_NE(bar.find("3.21e+07 p-steps/s"), std::string::npos) << bar;
  EXPECT_NE(bar.find("overlap 1.23%"), std::string::npos) << bar;
  EXPECT_EQ(progress_bar(flow, 30).size(), 29u);  // never wraps a 30-column terminal
  EXPECT_NE(progress_line(flow).find("t 150/600 (25.0%)"), std::string::npos);

  flow.set_time(700);  // past the end: clamped, not 117%
  EXPECT_DOUBLE_EQ(*flow_fraction(flow), 1.0);

  v1::Progress settling;
  settling.set_phase("settling");
  settling.set_time(12.5);
  settling.set_kinetic_per_grain(3.2e-4);
  settling.set_eta_seconds(-1);
  EXPECT_FALSE(flow_fraction(settling).has_value());
  const std::string s = progress_bar(settling, 200);
  EXPECT_EQ(std::count(s.begin(), s.end(), '%'), 1) << s;  // the overlap's, no percentage done
  EXPECT_NE(s.find("t 12.50"), std::string::npos) << s;
  EXPECT_NE(s.find("KE/grain 0.00032"), std::string::npos) << s;
  EXPECT_NE(s.find("ETA ?"), std::string::npos) << s;
}

TEST(ClientProgress, Durations) {
  EXPECT_EQ(format_duration(0), "0s");
  EXPECT_EQ(format_duration(59.4), "59s");
  EXPECT_EQ(format_duration(185), "3m05s");
  EXPECT_EQ(format_duration(3600 * 26 + 60 * 7), "26h07m");
  EXPECT_EQ(format_duration(-1), "?");
  EXPECT_EQ(format_duration(NAN), "?");
}

// ---- snapshots ----

// Part `index` of `count` of a 3 x 4 snapshot (nx = 3, ny = 4) at frame 5 whose
// field `name` has value 10 j + i in bin (i, j), rows [begin, begin + rows).
v1::Snapshot part(std::uint32_t index, std::uint32_t count) {
  v1::Snapshot s;
  s.set_frame(5);
  s.set_time(25);
  s.set_nx(3);
  s.set_ny(4);
  s.set_part_index(index);
  s.set_part_count(count);
  if (index == 0) {
    for (double x : {0, 2, 4, 6}) s.add_x_edges(x);
    for (double y : {0, 2, 4, 6, 8}) s.add_y_edges(y);
  }
  return s;
}

void add_rows(v1::Snapshot& s, const std::string& name, std::uint32_t begin, std::uint32_t rows) {
  v1::FieldPart* f = s.add_fields();
  f->set_name(name);
  f->set_unit("1");
  f->set_row_begin(begin);
  f->set_rows(rows);
  for (std::uint32_t j = begin; j < begin + rows; ++j)
    for (int i = 0; i < 3; ++i) f->add_values(10.0 * j + i);
}

TEST(ClientSnapshots, PartsInAnyOrderMakeOneSnapshot) {
  // Two fields split differently over three parts, the parts arriving 2, 0, 1.
  v1::Snapshot p0 = part(0, 3), p1 = part(1, 3), p2 = part(2, 3);
  add_rows(p0, "a", 0, 2);
  add_rows(p0, "b", 0, 1);
  add_rows(p1, "a", 2, 2);
  add_rows(p1, "b", 1, 2);
  add_rows(p2, "b", 3, 1);
  SnapshotAssembler assembler;
  EXPECT_FALSE(assembler.add(p2));
  EXPECT_FALSE(assembler.add(p0));
  EXPECT_EQ(assembler.incomplete(), std::vector<std::string>{"frame 5 (2 of 3 parts)"});
  const auto whole = assembler.add(p1);
  ASSERT_TRUE(whole);
  EXPECT_TRUE(assembler.incomplete().empty());
  EXPECT_EQ(whole->frame, 5u);
  EXPECT_EQ(whole->nx, 3u);
  EXPECT_EQ(whole->ny, 4u);
  EXPECT_EQ(whole->y_edges.size(), 5u);
  ASSERT_EQ(whole->fields.size(), 2u);
  EXPECT_EQ(whole->fields[0].name, "a");  // part 0's order, not the order of arrival
  for (const AssembledField& f : whole->fields) {
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 3; ++i) EXPECT_EQ(f.values[j * 3 + i], 10.0 * j + i) << f.name;
  }
}

TEST(ClientSnapshots, ALateWatcherMissesTheFirstPartsAndWritesNothing) {
  v1::Snapshot p1 = part(1, 2);
  add_rows(p1, "a", 2, 2);
  SnapshotAssembler assembler;
  EXPECT_FALSE(assembler.add(p1));
  EXPECT_EQ(assembler.incomplete(), std::vector<std::string>{"frame 5 (1 of 2 parts)"});
}

TEST(ClientSnapshots, MalformedPartsAreRefused) {
  {
    v1::Snapshot p = part(0, 1);
    add_rows(p, "a", 0, 3);  // a field lacking its last row
    SnapshotAssembler assembler;
    EXPECT_THROW(assembler.add(p), SnapshotError);
  }
  {
    v1::Snapshot p = part(0, 1);
    add_rows(p, "a", 2, 3);  // rows 2..5 of 4
    SnapshotAssembler assembler;
    EXPECT_THROW(assembler.add(p), SnapshotError);
  }
  {
    v1::Snapshot p = part(0, 1);
    add_rows(p, "a", 0, 4);
    p.mutable_fields(0)->add_values(1.0);  // 13 values for 4 rows of 3
    SnapshotAssembler assembler;
    EXPECT_THROW(assembler.add(p), SnapshotError);
  }
  {
    v1::Snapshot p0 = part(0, 2), again = part(0, 2);
    SnapshotAssembler assembler;
    EXPECT_FALSE(assembler.add(p0));
    EXPECT_THROW(assembler.add(again), SnapshotError);
    EXPECT_TRUE(assembler.incomplete().empty());  // the frame's parts are dropped
  }
}

TEST(ClientSnapshots, JsonReadsBackWithNullForNaN) {
  v1::Snapshot p = part(0, 1);
  add_rows(p, "u_x", 0, 4);
  p.mutable_fields(0)->set_unit("sqrt(g d_p)");
  p.mutable_fields(0)->set_values(4, NAN);  // bin (1, 1)
  p.mutable_fields(0)->set_values(0, 0.1);
  SnapshotAssembler assembler;
  const auto s = assembler.add(p);
  ASSERT_TRUE(s);
  TempDir dir;
  const fs::path path = write_snapshot(dir.path() / "new", *s);
  EXPECT_EQ(path, dir.path() / "new" / "snapshot-5.json");
  EXPECT_EQ(fs::directory_iterator(dir.path() / "new")->path(), path);  // no temporary left

  google::protobuf::Struct doc;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(read(path), &doc).ok()) << read(path);
  const auto& f = doc.fields();
  EXPECT_EQ(f.at("frame").number_value(), 5);
  EXPECT_EQ(f.at("time").number_value(), 25);
  EXPECT_EQ(f.at("nx").number_value(), 3);
  EXPECT_EQ(f.at("x_edges").list_value().values(3).number_value(), 6);
  const auto& u = f.at("fields").struct_value().fields().at("u_x").struct_value().fields();
  EXPECT_EQ(u.at("unit").string_value(), "sqrt(g d_p)");
  const auto& rows = u.at("values").list_value();
  ASSERT_EQ(rows.values_size(), 4);
  ASSERT_EQ(rows.values(2).list_value().values_size(), 3);
  EXPECT_EQ(rows.values(0).list_value().values(0).number_value(), 0.1);
  EXPECT_TRUE(rows.values(1).list_value().values(1).has_null_value());
  EXPECT_EQ(rows.values(3).list_value().values(2).number_value(), 32);  // bin (2, 3)
}

// ---- fetch ----

v1::ResultChunk chunk(const std::string& data, std::uint64_t offset, std::uint64_t total,
                      bool last = false, const std::string& sha = {}) {
  v1::ResultChunk c;
  c.set_data(data);
  c.set_offset(offset);
  c.set_total_bytes(total);
  c.set_last(last);
  c.set_sha256(sha);
  return c;
}

// SHA-256("abc"), FIPS 180-2 appendix B.1.
constexpr const char* kAbc = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";

TEST(ClientFetch, Sha256KnownAnswer) {
  EXPECT_EQ(sha256_hex("abc"), kAbc);
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(ClientFetch, ChunksWithTheRightDigestBecomeTheFile) {
  TempDir dir;
  const fs::path out = dir.path() / "result.h5";
  {
    ResultFile file(out);
    EXPECT_TRUE(fs::exists(file.partial_path()));
    file.add(chunk("a", 0, 3));
    file.add(chunk("bc", 1, 3, true,
                   "BA7816BF8F01CFEA414140DE5DAE2223B00361A396177A9CB410FF61F20015AD"));
    file.commit();
    EXPECT_EQ(file.sha256(), kAbc);
    EXPECT_EQ(file.bytes(), 3u);
  }
  EXPECT_EQ(read(out), "abc");
  EXPECT_FALSE(fs::exists(dir.path() / "result.h5.part"));
}

TEST(ClientFetch, AWrongDigestLeavesNoFile) {
  TempDir dir;
  const fs::path out = dir.path() / "result.h5";
  {
    ResultFile file(out);
    file.add(chunk("abd", 0, 3, true, kAbc));
    EXPECT_THROW(file.commit(), FetchError);
  }
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(dir.path() / "result.h5.part"));
}

TEST(ClientFetch, BrokenStreamsAreRefused) {
  TempDir dir;
  const fs::path out = dir.path() / "r.h5";
  {  // a gap
    ResultFile file(out);
    file.add(chunk("a", 0, 3));
    EXPECT_THROW(file.add(chunk("c", 2, 3, true, kAbc)), FetchError);
  }
  {  // the size changes
    ResultFile file(out);
    file.add(chunk("a", 0, 3));
    EXPECT_THROW(file.add(chunk("bc", 1, 4, true, kAbc)), FetchError);
  }
  {  // more than announced
    ResultFile file(out);
    EXPECT_THROW(file.add(chunk("abcd", 0, 3, true, kAbc)), FetchError);
  }
  {  // the stream ends before the last chunk
    ResultFile file(out);
    file.add(chunk("abc", 0, 3));
    EXPECT_THROW(file.commit(), FetchError);
  }
  {  // last, but short
    ResultFile file(out);
    file.add(chunk("ab", 0, 3, true, kAbc));
    EXPECT_THROW(file.commit(), FetchError);
  }
  {  // no digest
    ResultFile file(out);
    file.add(chunk("abc", 0, 3, true));
    EXPECT_THROW(file.commit(), FetchError);
  }
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(dir.path() / "r.h5.part"));
}

TEST(ClientFetch, AnEmptyFileIsAFile) {
  TempDir dir;
  const fs::path out = dir.path() / "empty";
  ResultFile file(out);
  file.add(chunk("", 0, 0, true, sha256_hex("")));
  file.commit();
  EXPECT_TRUE(fs::exists(out));
  EXPECT_EQ(fs::file_size(out), 0u);
}

// ---- exit codes ----

TEST(ClientExitCodes, TheDocumentedTable) {
  using grpc::StatusCode;
  EXPECT_EQ(exit_code_for(StatusCode::UNAVAILABLE), 3);
  EXPECT_EQ(exit_code_for(StatusCode::DEADLINE_EXCEEDED), 3);
  EXPECT_EQ(exit_code_for(StatusCode::NOT_FOUND), 4);
  EXPECT_EQ(exit_code_for(StatusCode::INVALID_ARGUMENT), 5);
  EXPECT_EQ(exit_code_for(StatusCode::RESOURCE_EXHAUSTED), 6);
  EXPECT_EQ(exit_code_for(StatusCode::FAILED_PRECONDITION), 7);
  for (StatusCode other : {StatusCode::CANCELLED, StatusCode::UNKNOWN, StatusCode::INTERNAL,
                           StatusCode::ALREADY_EXISTS, StatusCode::DATA_LOSS,
                           StatusCode::UNIMPLEMENTED})
    EXPECT_EQ(exit_code_for(other), 8) << status_code_name(other);
  EXPECT_EQ(exit_code_for(StatusCode::UNAUTHENTICATED), 9);
  EXPECT_EQ(exit_code_for(StatusCode::PERMISSION_DENIED), 9);
  EXPECT_EQ(status_code_name(StatusCode::RESOURCE_EXHAUSTED), "RESOURCE_EXHAUSTED");
  EXPECT_EQ(status_code_name(StatusCode::DEADLINE_EXCEEDED), "DEADLINE_EXCEEDED");
}

}  // namespace
}  // namespace granflow::client
