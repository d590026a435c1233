#include "executor.hpp"

#include <cstring>
#include <deque>
#include <fstream>
#include <stdexcept>

#include "config.hpp"
#include "local_executor.hpp"
#include "slurm_executor.hpp"

namespace granflow::server {

std::string RunEnd::describe() const {
  switch (how) {
    case How::exited: return "exit code " + std::to_string(code);
    case How::signalled: return "signal " + std::to_string(signal) + " (" + strsignal(signal) + ")";
    case How::lost:
      return "ended by the scheduler: " + (detail.empty() ? std::string("unknown") : detail);
    case How::detached: return "detached (the run goes on)";
  }
  return "unknown";
}

std::unique_ptr<Executor> make_executor(const Config& config) {
  if (config.executor == "slurm") return std::make_unique<SlurmExecutor>(config);
  return std::make_unique<LocalExecutor>(config.engine, config.engine_mpi, config.mpiexec);
}

std::string tail_lines(const std::string& path, int max_lines) {
  std::ifstream in(path);
  std::deque<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    lines.push_back(line);
    if (static_cast<int>(lines.size()) > max_lines) lines.pop_front();
  }
  std::string out;
  for (const std::string& l : lines) out += l + "\n";
  return out;
}

}  // namespace granflow::server
