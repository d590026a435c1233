#include "auth.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "resolve.hpp"
#include "granflow/util/sha256.hpp"
#include "text.hpp"

namespace granflow::server {
namespace {

constexpr std::string_view kBearer = "Bearer ";

bool hex64(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

ServerError unauthenticated(const std::string& why) {
  return {Problem::unauthenticated, why};
}

}  // namespace

std::string user_name_error(const std::string& user) {
  if (user.empty()) return "a user name is empty";
  if (user.size() > kMaxNameBytes)
    return "the user name has " + std::to_string(user.size()) + " bytes; at most " +
           std::to_string(kMaxNameBytes);
  for (char c : user)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-' &&
        c != '@')
      return "the user name '" + printable(user) + "' may hold only letters, digits and . _ - @";
  return {};
}

std::string token_file_permission_error(const std::string& path) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) return {};  // the read that follows says it is missing
  char mode[8];
  std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
  if ((st.st_mode & (S_IWGRP | S_IWOTH | S_IROTH)) != 0)
    return "--token-file " + path + " has mode " + mode + ": " +
           ((st.st_mode & (S_IWGRP | S_IWOTH)) ? "users other than its owner may change it"
                                               : "every user may read it") +
           " (and so add an account or learn who has one); chmod 600 " + path;
  if (st.st_uid != ::geteuid() && st.st_uid != 0)
    return "--token-file " + path + " belongs to uid " + std::to_string(st.st_uid) +
           ", neither this server's user (uid " + std::to_string(::geteuid()) +
           ") nor root: its owner could change the accounts; chown it";
  return {};
}

std::string token_hash(const std::string& token) {
  Sha256 h;
  h.update(token.data(), token.size());
  return h.hex();
}

std::string new_token() {
  std::ifstream random("/dev/urandom", std::ios::binary);
  unsigned char bytes[32];
  if (!random.read(reinterpret_cast<char*>(bytes), sizeof bytes))
    throw std::runtime_error("cannot read /dev/urandom for a token");
  std::string out = "gft_";
  char buf[3];
  for (unsigned char b : bytes) {
    std::snprintf(buf, sizeof buf, "%02x", b);
    out += buf;
  }
  return out;
}

Accounts::Accounts(std::string token_file, bool client_certificates)
    : token_file_(std::move(token_file)), client_certificates_(client_certificates) {
  table_ = token_file_.empty() ? std::make_shared<const Table>() : load(token_file_);
}

std::shared_ptr<const Accounts::Table> Accounts::load(const std::string& path) {
  if (const std::string refusal = token_file_permission_error(path); !refusal.empty())
    throw std::runtime_error(refusal);
  std::ifstream in(path);
  if (!in) throw std::runtime_error("--token-file: cannot read '" + path + "'");
  auto table = std::make_shared<Table>();
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const std::string where = "--token-file " + path + ":" + std::to_string(number) + ": ";
    std::istringstream fields(line);
    std::string kind, key, user, role, extra;
    if (!(fields >> kind) || kind.starts_with('#')) continue;
    if (!(fields >> key >> user >> role) || (fields >> extra && !extra.starts_with('#')))
      throw std::runtime_error(where + "expected '<token|cert> <key> <user> <user|admin>'");
    if (role != "user" && role != "admin")
      throw std::runtime_error(where + "role '" + printable(role) + "' is neither user nor admin");
    if (const std::string bad = user_name_error(user); !bad.empty())
      throw std::runtime_error(where + bad);
    const Account account{user, role == "admin"};
    if (kind == "token") {
      if (!hex64(key))
        throw std::runtime_error(where + "a token line holds the token's SHA-256 (64 lowercase hex "
                                         "digits), never the token");
      if (!table->tokens.emplace(key, account).second)
        throw std::runtime_error(where + "this token's hash is listed twice");
    } else if (kind == "cert") {
      if (!table->certs.emplace(key, account).second)
        throw std::runtime_error(where + "the certificate subject '" + printable(key) +
                                 "' is listed twice");
    } else {
      throw std::runtime_error(where + "unknown kind '" + printable(kind) + "' (token or cert)");
    }
  }
  return table;
}

void Accounts::reload() {
  if (token_file_.empty()) return;
  std::shared_ptr<const Table> fresh = load(token_file_);  // throws: the old table stays
  std::lock_guard lock(mu_);
  table_ = std::move(fresh);
}

bool Accounts::still_valid(const Identity& who) const {
  if (who.credential.empty()) return open();
  std::shared_ptr<const Table> table;
  {
    std::lock_guard lock(mu_);
    table = table_;
  }
  const bool token = who.credential.starts_with("token ");
  const auto& accounts = token ? table->tokens : table->certs;
  const auto it = accounts.find(who.credential.substr(token ? 6 : 5));
  return it != accounts.end() && it->second.user == who.user && it->second.admin == who.admin;
}

std::size_t Accounts::size() const {
  std::lock_guard lock(mu_);
  return table_->tokens.size() + table_->certs.size();
}

Identity Accounts::identify(const grpc::ServerContextBase& context) const {
  if (open()) return {"", true, ""};
  std::shared_ptr<const Table> table;
  {
    std::lock_guard lock(mu_);
    table = table_;
  }
  const auto& metadata = context.client_metadata();
  if (const auto it = metadata.find("authorization"); it != metadata.end()) {
    const std::string value(it->second.data(), it->second.size());
    if (!value.starts_with(kBearer))
      throw unauthenticated("authorization: expected 'Bearer <token>'");
    if (token_file_.empty())
      throw unauthenticated(
          "authorization: this server takes no tokens (it checks client certificates)");
    const std::string hash = token_hash(value.substr(kBearer.size()));
    const auto account = table->tokens.find(hash);
    if (account == table->tokens.end())
      throw unauthenticated("authorization: the token matches no account on this server");
    return {account->second.user, account->second.admin, "token " + hash};
  }
  if (client_certificates_) {
    const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
    if (auth && auth->IsPeerAuthenticated()) {
      const auto names = auth->FindPropertyValues("x509_common_name");
      const std::string cn =
          names.empty() ? std::string() : std::string(names[0].data(), names[0].size());
      const auto account = table->certs.find(cn);
      if (account == table->certs.end())
        throw ServerError(Problem::permission_denied,
                       "the client certificate (CN '" + printable(cn) +
                           "') was verified but has no account on this server");
      return {account->second.user, account->second.admin, "cert " + cn};
    }
  }
  throw unauthenticated(
      token_file_.empty()
          ? "this server needs a client certificate (--tls-cert and --tls-key)"
          : "this server needs a token: the metadata 'authorization: Bearer <token>' "
            "(granflow --token-file, or GRANFLOW_TOKEN)");
}

}  // namespace granflow::server
