// The error of a scene's field (scene.hpp, and the contact laws' own
// validation), apart so that a law's file can throw it without the scene.
#pragma once

#include <stdexcept>
#include <string>

namespace granflow {

// An error in a scene: `field` is the path in the scene schema
// ("walls[1].normal"), `what()` the whole sentence naming field and bound.
class SceneError : public std::runtime_error {
 public:
  SceneError(std::string field, const std::string& message)
      : std::runtime_error(field.empty() ? message : field + ": " + message),
        field_(std::move(field)),
        message_(message) {}
  const std::string& field() const { return field_; }
  // What is wrong, without the field (what() is "field: message").
  const std::string& message() const { return message_; }

 private:
  std::string field_;
  std::string message_;
};

}  // namespace granflow
