// The commands of the client that live in files of their own (main.cpp has
// the rest): watch (watch_command.cpp) and study (study_commands.cpp).
#pragma once

#include <string>

#include "args.hpp"
#include "connection.hpp"

namespace granflow::client {

// Follows job `id`'s events until it ends: exit 0 if it SUCCEEDED, 1 if it
// FAILED or was CANCELLED; watches again (from the next event) when the server
// goes away and comes back, for up to 10 minutes.
int watch(Connection& connection, const std::string& id, const WatchOptions& options);

// granflow study submit|watch|status|fetch (study.hpp).
int study(Invocation& inv);

}  // namespace granflow::client
