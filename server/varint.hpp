// Base-128 varints (7 bits a byte, least significant first, protobuf's
// encoding): the size before each message of the engine's report stream and
// of a job's event log.
#pragma once

#include <cstdint>
#include <string>

namespace granflow::server {

enum class VarintRead { ok, incomplete, too_long };

// Reads the varint at bytes[at], of at most 5 bytes (a 32-bit size): ok
// (*value set, `at` past it), incomplete (the bytes end inside it; `at` as
// it was) or too_long (no last byte within 5: not a size).
inline VarintRead read_varint(const std::string& bytes, std::size_t& at, std::uint64_t* value) {
  std::uint64_t v = 0;
  std::size_t p = at;
  for (int shift = 0; shift < 35; shift += 7) {
    if (p >= bytes.size()) return VarintRead::incomplete;
    const auto b = static_cast<unsigned char>(bytes[p++]);
    v |= static_cast<std::uint64_t>(b & 0x7f) << shift;
    if ((b & 0x80) == 0) {
      *value = v;
      at = p;
      return VarintRead::ok;
    }
  }
  return VarintRead::too_long;
}

inline void put_varint(std::string& out, std::uint64_t v) {
  while (v >= 0x80) {
    out.push_back(static_cast<char>((v & 0x7f) | 0x80));
    v >>= 7;
  }
  out.push_back(static_cast<char>(v));
}

}  // namespace granflow::server
