// SHA-256 of a file (OpenSSL's EVP), as lowercase hex.
#pragma once

#include <cstdint>
#include <string>

namespace granflow::server {

// Throws std::runtime_error when the file cannot be read; *bytes gets its size.
std::string sha256_file(const std::string& path, std::uint64_t* bytes);

// Incremental: update() with consecutive pieces, then hex().
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const void* data, std::size_t size);
  std::string hex();  // once, at the end

 private:
  void* ctx_;  // EVP_MD_CTX
};

}  // namespace granflow::server
