// What the local executor gives a job's engine in its environment
// (server/local_executor.hpp, engine_environment): OpenMP's spin at a barrier
// bounded, unless the server's own environment chooses.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "local_executor.hpp"

namespace granflow::server {
namespace {

std::map<std::string, std::string> g_env;

const char* fake_getenv(const char* name) {
  const auto it = g_env.find(name);
  return it == g_env.end() ? nullptr : it->second.c_str();
}

TEST(EngineEnvironment, BoundsTheSpinUnlessTheServerChooses) {
  g_env = {{"PATH", "/usr/bin"}};
  EXPECT_EQ(engine_environment(fake_getenv), (std::vector<std::string>{"GOMP_SPINCOUNT=1000"}));
  g_env = {{"OMP_WAIT_POLICY", "active"}};
  EXPECT_TRUE(engine_environment(fake_getenv).empty());
  g_env = {{"GOMP_SPINCOUNT", "300000"}};
  EXPECT_TRUE(engine_environment(fake_getenv).empty());
}

// The server's environment variable `name` set to `value` (or unset) for the
// test's scope, and put back after.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = std::string(old);
    if (value)
      ::setenv(name, value, 1);
    else
      ::unsetenv(name);
  }
  ~ScopedEnv() {
    if (old_)
      ::setenv(name_.c_str(), old_->c_str(), 1);
    else
      ::unsetenv(name_.c_str());
  }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  std::string name_;
  std::optional<std::string> old_;
};

// The child as the executor starts an engine: a shell in its place writes
// the two variables it was given.
std::string child_sees(const std::string& dir) {
  std::filesystem::create_directories(dir);
  LocalExecutor executor("/bin/sh");
  RunRequest run;
  run.job_id = "env";
  run.dir = dir;
  run.engine_args = {"-c", "printf '%s|%s' \"$GOMP_SPINCOUNT\" \"$OMP_WAIT_POLICY\" > env.txt"};
  const RunEnd end = executor.start(run)->wait([](const v1::EngineReport&, std::uint64_t) {});
  EXPECT_TRUE(end.exited(0)) << end.describe();
  std::ifstream in(dir + "/env.txt");
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(EngineEnvironment, TheEngineIsStartedWithIt) {
  const std::string dir =
      (std::filesystem::temp_directory_path() / ("granflow-env-" + std::to_string(::getpid())))
          .string();
  {
    ScopedEnv policy("OMP_WAIT_POLICY", nullptr), spin("GOMP_SPINCOUNT", nullptr);
    EXPECT_EQ(child_sees(dir + "/unset"), "1000|");
  }
  {
    // The test command's own choice (scripts/test.sh: passive) is left alone.
    ScopedEnv policy("OMP_WAIT_POLICY", "passive"), spin("GOMP_SPINCOUNT", nullptr);
    EXPECT_EQ(child_sees(dir + "/passive"), "|passive");
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace granflow::server
