// User text in a hostile world: how much of it the server accepts, and how it
// appears in errors and logs. Every string a request carries is bounded at
// submit (check_text), and quoted in errors and logs through printable(): its
// first characters only (a megabyte label must not come back as a megabyte
// of status message, which clients refuse as oversized metadata) with its
// control characters escaped (a label with a newline must not forge a log
// line, nor an ANSI escape repaint a terminal).
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace granflow::server {

// At most `max_bytes` bytes and no control character (bytes below 0x20 and
// 0x7f); throws ServerError invalid_argument naming `field` otherwise.
void check_text(std::string_view field, std::string_view value, std::size_t max_bytes);

// The first `max_chars` bytes of `value` with control characters escaped
// (\n, \t, \x1b ...), and "... (N bytes)" when it was cut.
std::string printable(std::string_view value, std::size_t max_chars = 64);

}  // namespace granflow::server
