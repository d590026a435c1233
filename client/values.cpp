// The values of the client's flags: numbers, lists, states (args.hpp).
#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <limits>
#include <string>
#include <system_error>

#include "args_internal.hpp"

namespace granflow::client {

using detail::fail;
using detail::quoted;

namespace {

// Splits on commas, keeping empty items (so that they can be refused).
std::vector<std::string_view> split(std::string_view text) {
  std::vector<std::string_view> items;
  for (std::size_t start = 0;;) {
    const auto comma = text.find(',', start);
    items.push_back(text.substr(start, comma - start));
    if (comma == std::string_view::npos) return items;
    start = comma + 1;
  }
}

}  // namespace

double parse_number(std::string_view flag, std::string_view text) {
  std::string_view digits = text;
  if (digits.starts_with('+')) digits.remove_prefix(1);  // from_chars takes no '+'
  double v = 0.0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
  if (digits.empty() || digits.starts_with('+') || end != digits.data() + digits.size() ||
      (ec != std::errc() && ec != std::errc::result_out_of_range)) {
    fail(flag, "expected a number, got " + quoted(text));
  }
  if (ec == std::errc::result_out_of_range || !std::isfinite(v)) {
    fail(flag, "expected a finite number, got " + quoted(text));
  }
  return v;
}

double parse_positive(std::string_view flag, std::string_view text) {
  const double v = parse_number(flag, text);
  if (!(v > 0.0)) fail(flag, "expected a number > 0, got " + quoted(text));
  return v;
}

std::string parse_nonempty(std::string_view flag, std::string_view text, std::string_view what) {
  if (text.empty()) fail(flag, "expected " + std::string(what) + ", got ''");
  return std::string(text);
}

std::uint64_t parse_unsigned(std::string_view flag, std::string_view text) {
  std::uint64_t v = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec == std::errc::result_out_of_range) {
    fail(flag, quoted(text) + " is too large (at most " +
                   std::to_string(std::numeric_limits<std::uint64_t>::max()) + ")");
  }
  if (text.empty() || ec != std::errc() || end != text.data() + text.size()) {
    fail(flag, "expected a non-negative integer, got " + quoted(text));
  }
  return v;
}

std::uint32_t parse_uint32(std::string_view flag, std::string_view text) {
  const std::uint64_t v = parse_unsigned(flag, text);
  constexpr std::uint64_t kMax = std::numeric_limits<std::uint32_t>::max();
  if (v > kMax) fail(flag, quoted(text) + " is too large (at most " + std::to_string(kMax) + ")");
  return static_cast<std::uint32_t>(v);
}

std::vector<double> parse_number_list(std::string_view flag, std::string_view text) {
  if (text.empty()) fail(flag, "expected numbers separated by commas, got ''");
  std::vector<double> out;
  const std::vector<std::string_view> items = split(text);
  for (std::size_t i = 0; i < items.size(); ++i) {
    const std::string where = " (item " + std::to_string(i + 1) + " of " + quoted(text) + ")";
    if (items[i].empty()) fail(flag, "empty item" + where);
    try {
      out.push_back(parse_number(flag, items[i]));
    } catch (const UsageError& e) {
      throw UsageError(e.what() + where);
    }
  }
  return out;
}

std::vector<std::string> parse_name_list(std::string_view flag, std::string_view text) {
  if (text.empty()) fail(flag, "expected names separated by commas, got ''");
  std::vector<std::string> out;
  const std::vector<std::string_view> items = split(text);
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (items[i].empty()) {
      fail(flag, "empty item (item " + std::to_string(i + 1) + " of " + quoted(text) + ")");
    }
    out.emplace_back(items[i]);
  }
  return out;
}

std::pair<std::string, std::string> parse_assignment(std::string_view flag, std::string_view text) {
  const auto eq = text.find('=');
  if (eq == std::string_view::npos || eq == 0)
    fail(flag,
         "expected PATH=VALUE (e.g. contacts.default_law.linear.mu=0.3), got " + quoted(text));
  return {std::string(text.substr(0, eq)), std::string(text.substr(eq + 1))};
}

std::vector<std::uint64_t> parse_unsigned_list(std::string_view flag, std::string_view text) {
  std::vector<std::uint64_t> out;
  for (const std::string& item : parse_name_list(flag, text)) {
    try {
      out.push_back(parse_unsigned(flag, item));
    } catch (const UsageError& e) {
      throw UsageError(std::string(e.what()) + " (in " + quoted(text) + ")");
    }
  }
  return out;
}

std::vector<v1::JobState> parse_states(std::string_view flag, std::string_view text) {
  std::vector<v1::JobState> out;
  for (const std::string& name : parse_name_list(flag, text)) {
    std::string upper = name;
    std::transform(upper.begin(), upper.end(), upper.begin(),
                   [](unsigned char c) { return static_cast<char>(std::toupper(c)); });
    if (upper == "CANCELED") upper = "CANCELLED";
    v1::JobState state = v1::JOB_STATE_UNSPECIFIED;
    if (upper == "JOB_STATE_UNSPECIFIED" || !v1::JobState_Parse(upper, &state)) {
      fail(flag, "expected queued, running, succeeded, failed or cancelled, got " + quoted(name));
    }
    out.push_back(state);
  }
  return out;
}

}  // namespace granflow::client
