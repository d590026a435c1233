#include "text.hpp"

#include <algorithm>
#include <cstdio>

#include "errors.hpp"

namespace granflow::server {
namespace {

bool control(unsigned char c) { return c < 0x20 || c == 0x7f; }

}  // namespace

namespace {

// The length of the UTF-8 sequence at value[i] and its code point; 0 when
// the bytes there are not one (an invalid or cut-short sequence).
std::size_t utf8_at(std::string_view value, std::size_t i, char32_t* code) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(value[i + k]); };
  const unsigned char c = b(0);
  std::size_t n = c >= 0xF0 && c < 0xF5 ? 4 : c >= 0xE0 ? 3 : c >= 0xC2 && c < 0xE0 ? 2 : 0;
  if (n == 0 || i + n > value.size()) return 0;
  char32_t cp = c & (n == 2 ? 0x1F : n == 3 ? 0x0F : 0x07);
  for (std::size_t k = 1; k < n; ++k) {
    if ((b(k) & 0xC0) != 0x80) return 0;
    cp = (cp << 6) | (b(k) & 0x3F);
  }
  // Overlong forms, surrogates and code points past U+10FFFF are not UTF-8.
  if ((n == 3 && cp < 0x800) || (n == 4 && (cp < 0x10000 || cp > 0x10FFFF)) ||
      (cp >= 0xD800 && cp <= 0xDFFF))
    return 0;
  *code = cp;
  return n;
}

}  // namespace

std::string printable(std::string_view value, std::size_t max_chars) {
  std::string out;
  const std::size_t n = std::min(value.size(), max_chars);
  out.reserve(n + 16);
  std::size_t i = 0;
  while (i < n) {
    const auto c = static_cast<unsigned char>(value[i]);
    char buf[16];
    if (c < 0x80) {
      if (c == '\n') out += "\\n";
      else if (c == '\t') out += "\\t";
      else if (c == '\r') out += "\\r";
      else if (c == '\\') out += "\\\\";
      else if (control(c)) {
        std::snprintf(buf, sizeof buf, "\\x%02x", c);
        out += buf;
      } else {
        out += static_cast<char>(c);
      }
      ++i;
      continue;
    }
    // Beyond ASCII: valid UTF-8 is kept, but for what ends or breaks a line
    // somewhere (C1 controls such as U+0085 NEL, U+2028 and U+2029), escaped
    // as \uXXXX; a byte that is no UTF-8 is escaped as \xNN.
    char32_t cp = 0;
    const std::size_t len = utf8_at(value, i, &cp);
    if (len == 0 || i + len > n) {
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
      ++i;
    } else if ((cp >= 0x80 && cp <= 0x9F) || cp == 0x2028 || cp == 0x2029) {
      std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(cp));
      out += buf;
      i += len;
    } else {
      out.append(value.substr(i, len));
      i += len;
    }
  }
  if (value.size() > n) out += "... (" + std::to_string(value.size()) + " bytes)";
  return out;
}

void check_text(std::string_view field, std::string_view value, std::size_t max_bytes) {
  if (value.size() > max_bytes)
    throw ServerError(Problem::invalid_argument,
                   std::string(field) + ": " + std::to_string(value.size()) + " bytes; at most " +
                       std::to_string(max_bytes));
  for (std::size_t i = 0; i < value.size(); ++i)
    if (control(static_cast<unsigned char>(value[i])))
      throw ServerError(Problem::invalid_argument,
                        std::string(field) + ": '" + printable(value) +
                            "' holds a control character (byte " + std::to_string(i) +
                            "); text fields take printable characters only");
}

}  // namespace granflow::server
