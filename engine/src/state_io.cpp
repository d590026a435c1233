#include "granflow/state_io.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>

namespace granflow {
namespace {

constexpr char kMagic[8] = {'G', 'F', 'C', 'K', 'P', 'T', '\r', '\n'};
constexpr std::uint32_t kByteOrderMark = 0x01020304;
constexpr std::size_t kHeaderBytes = 32;

[[noreturn]] void sys_fail(const std::string& path, const char* call) {
  throw std::runtime_error("checkpoint " + path + ": " + call + " failed: " +
                           std::strerror(errno));
}

void write_all(int fd, const std::string& path, const char* data, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd, data, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      const int saved = errno;
      ::close(fd);
      errno = saved;
      sys_fail(path, "write");
    }
    data += w, n -= static_cast<std::size_t>(w);
  }
}

}  // namespace

std::uint64_t fnv1a64(std::string_view bytes) {
  std::uint64_t h = 14695981039346656037ull;
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  return h;
}

std::uint64_t write_checkpoint_file(const std::string& path, const CheckpointSections& sections) {
  StateWriter payload;
  for (const auto& [tag, bytes] : sections) {
    if (tag.size() != 4) throw std::invalid_argument("checkpoint section tag '" + tag + "' is not 4 characters");
    std::uint32_t t;
    std::memcpy(&t, tag.data(), 4);
    payload.u32(t);
    payload.str(bytes);
  }
  StateWriter header;
  for (const char c : kMagic) header.put(c);
  header.u32(kCheckpointVersion);
  header.u32(kByteOrderMark);
  header.u64(payload.bytes().size());
  header.u64(fnv1a64(payload.bytes()));

  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) sys_fail(tmp, "open");
  write_all(fd, tmp, header.bytes().data(), header.bytes().size());
  write_all(fd, tmp, payload.bytes().data(), payload.bytes().size());
  if (::fsync(fd) != 0) {
    const int saved = errno;
    ::close(fd);
    errno = saved;
    sys_fail(tmp, "fsync");
  }
  if (::close(fd) != 0) sys_fail(tmp, "close");
  if (::rename(tmp.c_str(), path.c_str()) != 0) sys_fail(path, "rename");
  // The rename is durable once the directory is.
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  if (dir.empty()) dir = ".";
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return header.bytes().size() + payload.bytes().size();
}

CheckpointSections read_checkpoint_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw StateError("checkpoint " + path + ": cannot be opened");
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string what = "checkpoint " + path;
  if (data.size() < kHeaderBytes || std::memcmp(data.data(), kMagic, sizeof kMagic) != 0)
    throw StateError(what + ": not a granflow checkpoint (no GFCKPT header; " +
                     std::to_string(data.size()) + " bytes)");
  StateReader header(std::string_view(data).substr(sizeof kMagic, kHeaderBytes - sizeof kMagic),
                     what + " header");
  const std::uint32_t version = header.u32();
  const std::uint32_t bom = header.u32();
  const std::uint64_t size = header.u64();
  const std::uint64_t hash = header.u64();
  if (bom != kByteOrderMark)
    throw StateError(what + ": written on a machine of the other byte order");
  if (version != kCheckpointVersion)
    throw StateError(what + ": format version " + std::to_string(version) +
                     ", this engine reads version " + std::to_string(kCheckpointVersion));
  if (data.size() - kHeaderBytes != size)
    throw StateError(what + ": truncated or padded: the header promises " + std::to_string(size) +
                     " bytes of payload, the file has " +
                     std::to_string(data.size() - kHeaderBytes));
  const std::string_view payload = std::string_view(data).substr(kHeaderBytes);
  if (fnv1a64(payload) != hash)
    throw StateError(what + ": corrupt: the payload's hash does not match the header's");
  CheckpointSections out;
  StateReader r(payload, what);
  while (r.remaining() > 0) {
    const std::uint32_t t = r.u32();
    std::string tag(4, ' ');
    std::memcpy(tag.data(), &t, 4);
    std::string bytes = r.str();
    if (!out.emplace(tag, std::move(bytes)).second)
      throw StateError(what + ": section '" + tag + "' appears twice");
  }
  return out;
}

}  // namespace granflow
