// HDF5 C API helpers shared by the engine's HDF5 code (the writer, the
// summary): an owning identifier, a scope without HDF5's error printing, and
// HDF5's reason for the last failure. Internal to the engine library.
#pragma once

#include <hdf5.h>

#include <string>
#include <utility>

namespace granflow::hdf5 {

// Owns one HDF5 identifier and closes it with the matching H5?close.
class Handle {
 public:
  using Close = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Close close) : id_(id), close_(close) {}
  Handle(Handle&& o) noexcept : id_(std::exchange(o.id_, H5I_INVALID_HID)), close_(o.close_) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = std::exchange(o.id_, H5I_INVALID_HID);
      close_ = o.close_;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }

  hid_t get() const { return id_; }
  void reset() {
    if (id_ >= 0 && close_ != nullptr) close_(id_);
    id_ = H5I_INVALID_HID;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  Close close_ = nullptr;
};

// Switches off HDF5's printing of its error stack for the scope and restores
// whatever handler was installed before (other code in the process may want it).
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

// HDF5's reason for the last failure, "<API call>: <innermost description>",
// and clears the error stack.
inline std::string hdf5_reason() {
  struct Walk {
    std::string api;
    std::string innermost;
  } walk;
  // Upward: from the function that detected the error out to the API call.
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned n, const H5E_error2_t* e, void* data) -> herr_t {
        auto* w = static_cast<Walk*>(data);
        if (n == 0 && e->desc != nullptr) w->innermost = e->desc;
        if (e->func_name != nullptr) w->api = e->func_name;
        return 0;
      },
      &walk);
  H5Eclear2(H5E_DEFAULT);
  if (walk.api.empty() && walk.innermost.empty()) return "no HDF5 error recorded";
  return walk.api + ": " + walk.innermost;
}

}  // namespace granflow::hdf5
