#include "text.hpp"

#include <algorithm>
#include <cstdio>

#include "errors.hpp"

namespace granflow::server {
namespace {

bool control(unsigned char c) { return c < 0x20 || c == 0x7f; }

}  // namespace

std::string printable(std::string_view value, std::size_t max_chars) {
  std::string out;
  const std::size_t n = std::min(value.size(), max_chars);
  out.reserve(n + 16);
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(value[i]);
    if (c == '\n') out += "\\n";
    else if (c == '\t') out += "\\t";
    else if (c == '\r') out += "\\r";
    else if (c == '\\') out += "\\\\";
    else if (control(c)) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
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
                     std::string(field) + ": '" + printable(value) + "' holds a control character (byte " +
                         std::to_string(i) + "); text fields take printable characters only");
}

}  // namespace granflow::server
