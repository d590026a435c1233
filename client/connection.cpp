#include "connection.hpp"

#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <fcntl.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "args.hpp"
#include "fetch.hpp"
#include "granflow/v1/service.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "status.hpp"
#include "study.hpp"
#include "watch.hpp"

namespace granflow::client {
namespace {

// Keepalive pings on an idle stream: a watch of a queued job can go minutes
// without an event. Servers refuse pings more often than every 5 minutes
// without data by default (GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS),
// so ping every 6.
constexpr int kKeepaliveTimeMs = 6 * 60 * 1000;
constexpr int kKeepaliveTimeoutMs = 20 * 1000;

std::string read_text_file(const std::string& flag, const std::string& path) {
  return read_bounded_file(flag, path, kMaxCredentialFileBytes);
}

// Whether a target reaches only this machine (a token may go there in plaintext).
bool loopback_target(std::string target) {
  if (target.starts_with("unix:")) return true;
  if (const auto scheme = target.find(":///"); scheme != std::string::npos)
    target = target.substr(scheme + 4);
  std::string host = target.substr(0, target.rfind(':'));
  if (host.starts_with("[") && host.ends_with("]")) host = host.substr(1, host.size() - 2);
  if (host == "localhost") return true;
  // An address, not a name that merely starts with "127." (127.example.org).
  in_addr v4{};
  in6_addr v6{};
  if (inet_pton(AF_INET, host.c_str(), &v4) == 1) return (ntohl(v4.s_addr) >> 24) == 127;
  return inet_pton(AF_INET6, host.c_str(), &v6) == 1 && IN6_IS_ADDR_LOOPBACK(&v6);
}

// TLS (--tls-ca, a client certificate with --tls-cert/--tls-key) or plaintext.
std::shared_ptr<grpc::ChannelCredentials> channel_credentials(const GlobalOptions& o) {
  if (o.tls_cert.empty() != o.tls_key.empty())
    throw Failure(kExitUsage, "--tls-cert and --tls-key go together");
  if (o.tls_ca.empty() && o.tls_cert.empty()) return grpc::InsecureChannelCredentials();
  grpc::SslCredentialsOptions s;  // without --tls-ca: the system's roots
  if (!o.tls_ca.empty()) s.pem_root_certs = read_text_file("--tls-ca", o.tls_ca);
  if (!o.tls_cert.empty()) {
    s.pem_cert_chain = read_text_file("--tls-cert", o.tls_cert);
    s.pem_private_key = read_text_file("--tls-key", o.tls_key);
  }
  return grpc::SslCredentials(s);
}

// The token to send: --token-file's (its first line), else $GRANFLOW_TOKEN.
std::string call_token(const GlobalOptions& o) {
  std::string token = o.token;
  if (!o.token_file.empty()) {
    token = read_text_file("--token-file", o.token_file);
    token = token.substr(0, token.find_first_of("\r\n"));
  }
  while (!token.empty() && (token.back() == ' ' || token.back() == '\t')) token.pop_back();
  const bool tls = !o.tls_ca.empty() || !o.tls_cert.empty();
  if (!token.empty() && !tls && !loopback_target(o.server))
    throw Failure(kExitUsage, "refusing to send a token in plaintext to " + o.server +
                                  ": connect with TLS (--tls-ca or GRANFLOW_TLS_CA)");
  return token;
}

}  // namespace

Connection::Connection(const GlobalOptions& options)
    : timeout_(std::chrono::duration_cast<std::chrono::milliseconds>(
          // at most a year: a longer one would overflow the clock
          std::chrono::duration<double>(std::min(options.timeout_seconds, 3.2e7)))),
      token_(call_token(options)) {
  char seconds[32];
  std::snprintf(seconds, sizeof seconds, "%g", options.timeout_seconds);
  seconds_ = seconds;
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, kKeepaliveTimeMs);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, kKeepaliveTimeoutMs);
  channel_ = grpc::CreateCustomChannel(options.server, channel_credentials(options), args);
  // Waits through the channel's reconnect backoff, so a server that is
  // starting up is found if it listens within the timeout.
  if (!channel_->WaitForConnected(std::chrono::system_clock::now() + timeout_)) {
    throw RpcFailure(grpc::Status(grpc::StatusCode::UNAVAILABLE,
                                  "cannot reach the server at " + options.server + " within " +
                                      seconds_ + " s (--server, --timeout)"));
  }
  stub_ = v1::Granflow::NewStub(channel_);
}

FetchedFile download(Connection& connection, const std::string& id, const std::string& file,
                     const std::filesystem::path& path,
                     const std::vector<std::string>& frame_fields, bool partial) {
  ResultFile out(path);
  grpc::ClientContext context;  // no deadline: large files take as long as they take
  connection.prepare(context);
  v1::FetchResultRequest request;
  request.set_id(id);
  request.set_file(file);
  for (const std::string& name : frame_fields) request.add_frame_fields(name);
  request.set_partial(partial);
  std::unique_ptr<grpc::ClientReader<v1::ResultChunk>> reader =
      connection.stub().FetchResult(&context, request);
  v1::ResultChunk chunk;
  while (reader->Read(&chunk)) {
    try {
      out.add(chunk);
    } catch (const FetchError&) {
      context.TryCancel();
      reader->Finish();
      throw;
    }
  }
  grpc::Status status = reader->Finish();
  if (!status.ok()) throw RpcFailure(std::move(status));
  out.commit();
  return {path.filename().string(), out.bytes(), out.sha256(), frame_fields, partial};
}

std::string read_bounded_file(const std::string& what, const std::string& path,
                              std::size_t max_bytes) {
  // Non-blocking, so that a FIFO nobody writes to does not hang the open; then
  // a regular file only (not a FIFO, a device such as /dev/zero, a directory).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
  if (fd < 0)
    throw Failure(kExitUsage, what + ": cannot read '" + path + "': " + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st{};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode))
    throw Failure(kExitUsage, what + ": '" + path + "' is not a regular file (a directory, a FIFO "
                                     "or a device); give a file");
  if (static_cast<std::uint64_t>(st.st_size) > max_bytes)
    throw Failure(kExitUsage, what + ": '" + path + "' has " + std::to_string(st.st_size) +
                                  " bytes; at most " + std::to_string(max_bytes));
  std::string text;
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0)
      throw Failure(kExitUsage, what + ": cannot read '" + path + "': " + std::strerror(errno));
    if (n == 0) break;
    text.append(buf, static_cast<std::size_t>(n));
    if (text.size() > max_bytes)  // it grew while read
      throw Failure(kExitUsage, what + ": '" + path + "' has more than " +
                                    std::to_string(max_bytes) + " bytes");
  }
  return text;
}

std::string read_file(const std::string& path) {
  return read_bounded_file("scene file", path, kMaxSceneFileBytes);
}

}  // namespace granflow::client
