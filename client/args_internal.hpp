// What the command line's parts share (args.cpp, help.cpp, values.cpp):
// the error of a flag, quoting, and the commands' help entries.
#pragma once

#include <string>
#include <string_view>

#include "args.hpp"

namespace granflow::client::detail {

// Built by appending: GCC 12's -Wrestrict misfires on "'" + std::string(text) + "'".
inline std::string quoted(std::string_view text) {
  std::string out;
  out.reserve(text.size() + 2);
  out.push_back('\'');
  out.append(text);
  out.push_back('\'');
  return out;
}

[[noreturn]] inline void fail(std::string_view flag, const std::string& what) {
  throw UsageError(std::string(flag) + ": " + what);
}

// A command's name, its enum, and its help text.
struct CommandHelp {
  std::string_view name;
  Command command;
  std::string_view text;  // synopsis and description
};

const CommandHelp* find_command(std::string_view name);  // nullptr if none
std::string command_names();                             // "submit, watch, ..."

}  // namespace granflow::client::detail
