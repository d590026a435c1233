// SHA-256 (OpenSSL's EVP) as 64 lowercase hex digits: the one helper the
// client and the server share (result files, downloads, token hashes). Its
// own library, granflow_sha256, so the engine does not link OpenSSL.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

namespace granflow {

// Incremental: update() with consecutive pieces, then hex() once. Errors
// (OpenSSL failing) throw std::runtime_error.
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const void* data, std::size_t size);
  void update(std::string_view data) { update(data.data(), data.size()); }
  std::string hex();

 private:
  struct Context;
  std::unique_ptr<Context> ctx_;
};

std::string sha256_hex(std::string_view data);

// The digest of a file's bytes; *bytes (if given) gets its size. Throws
// std::runtime_error naming the file when it cannot be read.
std::string sha256_file(const std::filesystem::path& path, std::uint64_t* bytes = nullptr);

}  // namespace granflow
