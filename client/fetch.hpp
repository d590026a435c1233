// The receiving end of FetchResult: chunks written to FILE.part in order, their
// SHA-256 computed on the way (granflow/util/sha256.hpp), and FILE only once the size and
// the digest match what the server announced.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>

#include "granflow/util/sha256.hpp"
#include "granflow/v1/service.pb.h"

namespace granflow::client {

// A download that cannot be trusted (a gap, a size or digest mismatch) or a
// local file that cannot be written. Exit code 8.
class FetchError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ResultFile {
 public:
  // Creates (truncates) `path`.part.
  explicit ResultFile(std::filesystem::path path);
  // Removes `path`.part unless commit() succeeded.
  ~ResultFile();
  ResultFile(const ResultFile&) = delete;
  ResultFile& operator=(const ResultFile&) = delete;

  // Appends one chunk. Throws FetchError when it does not continue the file
  // (offset), changes total_bytes, runs past it, or follows the last chunk.
  void add(const v1::ResultChunk& chunk);

  // Checks that the last chunk came, that the size is total_bytes and that the
  // SHA-256 is the last chunk's, then renames `path`.part to `path`. Throws
  // FetchError otherwise (and the destructor removes the partial file).
  void commit();

  std::uint64_t bytes() const { return written_; }
  const std::string& sha256() const { return digest_; }  // after commit()
  const std::filesystem::path& partial_path() const { return partial_; }

 private:
  std::filesystem::path path_, partial_;
  std::FILE* file_ = nullptr;
  Sha256 hasher_;
  std::uint64_t written_ = 0;
  std::uint64_t total_ = 0;
  bool have_total_ = false;
  bool last_ = false;
  bool committed_ = false;
  std::string expected_digest_;  // from the last chunk
  std::string digest_;
};

}  // namespace granflow::client
