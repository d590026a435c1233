#include "fetch.hpp"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <system_error>

namespace granflow::client {

namespace {

std::string lower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return text;
}

}  // namespace

ResultFile::ResultFile(std::filesystem::path path) : path_(std::move(path)), partial_(path_) {
  partial_ += ".part";
  file_ = std::fopen(partial_.c_str(), "wb");
  if (!file_) throw FetchError("cannot create " + partial_.string() + ": " + std::strerror(errno));
}

ResultFile::~ResultFile() {
  if (file_) std::fclose(file_);
  if (!committed_) {
    std::error_code ignored;
    std::filesystem::remove(partial_, ignored);
  }
}

void ResultFile::add(const v1::ResultChunk& chunk) {
  if (last_)
    throw FetchError("a chunk after the last one (offset " + std::to_string(chunk.offset()) + ")");
  if (!have_total_) {
    total_ = chunk.total_bytes();
    have_total_ = true;
  } else if (chunk.total_bytes() != total_) {
    throw FetchError("the file's size changed from " + std::to_string(total_) + " to " +
                     std::to_string(chunk.total_bytes()) + " bytes during the download");
  }
  if (chunk.offset() != written_) {
    throw FetchError("a chunk at offset " + std::to_string(chunk.offset()) + ", expected " +
                     std::to_string(written_));
  }
  const std::string& data = chunk.data();
  if (data.size() > total_ - written_) {
    throw FetchError("chunks run past the announced " + std::to_string(total_) + " bytes");
  }
  if (!data.empty() && std::fwrite(data.data(), 1, data.size(), file_) != data.size()) {
    throw FetchError("cannot write " + partial_.string() + ": " + std::strerror(errno));
  }
  hasher_.update(data);
  written_ += data.size();
  if (chunk.last()) {
    last_ = true;
    expected_digest_ = lower(chunk.sha256());
  }
}

void ResultFile::commit() {
  if (!last_) {
    throw FetchError("the stream ended before the last chunk (" + std::to_string(written_) +
                     " of " + std::to_string(total_) + " bytes)");
  }
  if (written_ != total_) {
    throw FetchError("got " + std::to_string(written_) + " bytes, the server announced " +
                     std::to_string(total_));
  }
  digest_ = hasher_.hex();
  if (expected_digest_.empty()) throw FetchError("the last chunk carries no SHA-256");
  if (digest_ != expected_digest_) {
    throw FetchError("SHA-256 mismatch: the file received has " + digest_ + ", the server sent " +
                     expected_digest_);
  }
  const bool flushed = std::fflush(file_) == 0 && ::fsync(::fileno(file_)) == 0;
  const int flush_errno = errno;
  const bool closed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (!flushed || !closed) {
    throw FetchError("cannot write " + partial_.string() + ": " + std::strerror(flush_errno));
  }
  std::error_code ec;
  std::filesystem::rename(partial_, path_, ec);
  if (ec) {
    throw FetchError("cannot rename " + partial_.string() + " to " + path_.string() + ": " +
                     ec.message());
  }
  committed_ = true;
}

}  // namespace granflow::client
