#include "fetch.hpp"

#include <openssl/evp.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <system_error>

namespace granflow::client {

namespace {

std::string hex(const unsigned char* bytes, unsigned int n) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out;
  out.reserve(2 * n);
  for (unsigned int i = 0; i < n; ++i) {
    out.push_back(kDigits[bytes[i] >> 4]);
    out.push_back(kDigits[bytes[i] & 0xf]);
  }
  return out;
}

std::string lower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return text;
}

}  // namespace

struct Sha256::Context {
  EVP_MD_CTX* md = EVP_MD_CTX_new();
  ~Context() { EVP_MD_CTX_free(md); }
};

Sha256::Sha256() : ctx_(std::make_unique<Context>()) {
  if (!ctx_->md || EVP_DigestInit_ex(ctx_->md, EVP_sha256(), nullptr) != 1) {
    throw FetchError("cannot start SHA-256 (OpenSSL EVP)");
  }
}

Sha256::~Sha256() = default;

void Sha256::update(std::string_view data) {
  if (EVP_DigestUpdate(ctx_->md, data.data(), data.size()) != 1) throw FetchError("SHA-256 failed");
}

std::string Sha256::finish_hex() {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  if (EVP_DigestFinal_ex(ctx_->md, digest, &n) != 1) throw FetchError("SHA-256 failed");
  return hex(digest, n);
}

std::string sha256_hex(std::string_view data) {
  Sha256 h;
  h.update(data);
  return h.finish_hex();
}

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
  digest_ = hasher_.finish_hex();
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
