// Checking refusals: a call throws a SceneError at the expected field whose
// message says what it must.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "granflow/scene.hpp"

namespace granflow::testing {

// call() throws a SceneError whose field() is `field` and whose message
// contains every one of `parts` and none of `absent`.
template <class Call>
::testing::AssertionResult throws_scene_error(Call&& call, const std::string& field,
                                              const std::vector<std::string>& parts,
                                              const std::vector<std::string>& absent = {}) {
  try {
    call();
  } catch (const SceneError& e) {
    const std::string what = e.what();
    if (e.field() != field) {
      return ::testing::AssertionFailure()
             << "field() is \"" << e.field() << "\", expected \"" << field << "\": " << what;
    }
    for (const std::string& p : parts) {
      if (what.find(p) == std::string::npos)
        return ::testing::AssertionFailure() << "message lacks \"" << p << "\": " << what;
    }
    for (const std::string& p : absent) {
      if (what.find(p) != std::string::npos)
        return ::testing::AssertionFailure() << "message has \"" << p << "\": " << what;
    }
    return ::testing::AssertionSuccess() << what;
  }
  return ::testing::AssertionFailure() << "accepted; expected an error at " << field;
}

}  // namespace granflow::testing
