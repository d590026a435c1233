// Binary state for checkpoints: a byte stream that the parts of a run write
// their state into (StateWriter) and read it back from (StateReader), and the
// checkpoint file that holds such streams as named sections.
//
// Values are written in the host's byte order (the file records it, and a
// file of the other order is refused): fixed-width integers, IEEE doubles bit
// for bit (a restored run must continue exactly), strings and arrays as a
// u64 count followed by the elements. Nothing is aligned.
//
// Checkpoint file, format version 1 (write_checkpoint_file below):
//
//   offset  size  what
//   0       8     magic "GFCKPT\r\n" (the CR LF catches text-mode mangling)
//   8       4     u32 format version (kCheckpointVersion)
//   12      4     u32 byte-order mark 0x01020304 as written by the host
//   16      8     u64 payload size P in bytes
//   24      8     u64 FNV-1a 64 hash of the payload
//   32      P     payload: sections, each
//                   u32 tag (four ASCII characters, e.g. "SIM "), u64 size S,
//                   S bytes of the section's StateWriter stream
//
// A reader refuses a file whose magic, version, byte order, size or hash is
// wrong, naming what is wrong; the sections' contents are checked by their
// readers (every read is bounds-checked: a truncated section is an error, not
// a crash). Which sections a run writes, and what each holds, is its
// writer's business (granflow-engine run: engine/cli/main.cpp).
#pragma once

#include <cstdint>
#include <cstring>
#include <map>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "granflow/vec.hpp"

namespace granflow {

// A checkpoint that cannot be read or does not fit the run that reads it.
class StateError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class StateWriter {
 public:
  template <class T>
    requires std::is_trivially_copyable_v<T>
  void put(const T& v) {
    const auto* p = reinterpret_cast<const char*>(&v);
    buf_.append(p, sizeof(T));
  }
  void u8(std::uint8_t v) { put(v); }
  void u32(std::uint32_t v) { put(v); }
  void u64(std::uint64_t v) { put(v); }
  void i64(std::int64_t v) { put(v); }
  void f64(double v) { put(v); }
  void boolean(bool v) { u8(v ? 1 : 0); }
  void vec3(const Vec3& v) { f64(v.x()), f64(v.y()), f64(v.z()); }
  void str(std::string_view s) {
    u64(s.size());
    buf_.append(s.data(), s.size());
  }
  template <class T>
    requires std::is_trivially_copyable_v<T>
  void array(const std::vector<T>& v) {
    u64(v.size());
    if (!v.empty()) buf_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }

  const std::string& bytes() const { return buf_; }
  std::string take() { return std::move(buf_); }

 private:
  std::string buf_;
};

class StateReader {
 public:
  // `what` names the stream in errors ("checkpoint c.ckpt, section SIM").
  StateReader(std::string_view data, std::string what) : data_(data), what_(std::move(what)) {}

  template <class T>
    requires std::is_trivially_copyable_v<T>
  T get() {
    need(sizeof(T), "a value");
    T v;
    std::memcpy(&v, data_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  std::uint8_t u8() { return get<std::uint8_t>(); }
  std::uint32_t u32() { return get<std::uint32_t>(); }
  std::uint64_t u64() { return get<std::uint64_t>(); }
  std::int64_t i64() { return get<std::int64_t>(); }
  double f64() { return get<double>(); }
  bool boolean() {
    const std::uint8_t v = u8();
    if (v > 1) fail("a boolean of value " + std::to_string(v));
    return v == 1;
  }
  Vec3 vec3() {
    const double x = f64(), y = f64(), z = f64();
    return {x, y, z};
  }
  std::string str() {
    const std::uint64_t n = u64();
    need(n, "a string");
    std::string s(data_.substr(pos_, n));
    pos_ += n;
    return s;
  }
  template <class T>
    requires std::is_trivially_copyable_v<T>
  std::vector<T> array() {
    const std::uint64_t n = u64();
    if (n > remaining() / sizeof(T))
      fail("truncated: an array of " + std::to_string(n) + " elements of " +
           std::to_string(sizeof(T)) + " bytes, " + std::to_string(remaining()) +
           " bytes are left");
    std::vector<T> v(n);
    if (n > 0) std::memcpy(v.data(), data_.data() + pos_, n * sizeof(T));
    pos_ += n * sizeof(T);
    return v;
  }
  // An array that must hold `n` elements.
  template <class T>
  std::vector<T> array(std::size_t n, std::string_view name) {
    std::vector<T> v = array<T>();
    if (v.size() != n)
      fail(std::string(name) + " of " + std::to_string(v.size()) + " entries where " +
           std::to_string(n) + " are expected");
    return v;
  }

  std::size_t remaining() const { return data_.size() - pos_; }
  // Throws unless every byte was read (a section longer than its reader).
  void expect_end() const {
    if (remaining() != 0)
      fail(std::to_string(remaining()) + " bytes left over after the last value");
  }
  [[noreturn]] void fail(const std::string& problem) const {
    throw StateError(what_ + ": " + problem + " (at byte " + std::to_string(pos_) + " of " +
                     std::to_string(data_.size()) + ")");
  }
  const std::string& what() const { return what_; }

 private:
  void need(std::uint64_t n, const char* thing) const {
    if (n > data_.size() - pos_)
      fail(std::string("truncated: ") + thing + " needs " + std::to_string(n) + " bytes, " +
           std::to_string(data_.size() - pos_) + " are left");
  }
  std::string_view data_;
  std::size_t pos_ = 0;
  std::string what_;
};

inline constexpr std::uint32_t kCheckpointVersion = 1;

// FNV-1a, 64 bit: the checkpoint's payload hash, and the scene text's.
std::uint64_t fnv1a64(std::string_view bytes);

// Sections by tag (four characters).
using CheckpointSections = std::map<std::string, std::string>;

// Writes the sections to path + ".tmp", fsyncs it, renames it onto `path`
// and fsyncs the directory, so that `path` always holds a whole checkpoint,
// the old or the new one, whenever the process dies. Returns the bytes
// written. Throws std::runtime_error naming the path and the failing call.
std::uint64_t write_checkpoint_file(const std::string& path, const CheckpointSections& sections);

// Reads and verifies a checkpoint file; throws StateError naming the path and
// what is wrong (missing, not a checkpoint, other version or byte order,
// truncated, hash mismatch, a section tag twice).
CheckpointSections read_checkpoint_file(const std::string& path);

}  // namespace granflow
