// Who is calling: the accounts of a token file, and each call's identity.
//
// The token file (--token-file) lists accounts, one per line:
//
//   # comments and blank lines are ignored
//   token <sha-256 of the token, 64 hex digits> <user> <user|admin>
//   cert  <client certificate subject CN> <user> <user|admin>
//
// Tokens are stored hashed: the file never holds one (`granflow-server
// make-token USER ROLE --token-file FILE` makes a token, prints it once and
// appends its line). A call presents its token as the metadata
// `authorization: Bearer <token>`; with --tls-client-ca, a client certificate
// the server verified names its account by its subject's common name.
//
// A call is authenticated by its token when it carries one, else by its
// certificate; a token that matches no account is UNAUTHENTICATED, so is a
// call with neither; a verified certificate whose CN has no `cert` line is
// PERMISSION_DENIED (the peer is known, but has no account here). Without a
// token file and client CA there is no authentication: every call is the
// anonymous admin (only allowed on loopback, or with --insecure; config.hpp).
//
// SIGHUP reloads the file (reload()): a token removed from it is refused from
// the next call on, one added is accepted; a file that no longer parses keeps
// the accounts loaded before (and reload() throws, for the log).
#pragma once

#include <grpcpp/server_context.h>

#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

namespace granflow::server {

struct Identity {
  std::string user;    // the account; "" for the anonymous caller of an open server
  bool admin = false;  // sees and acts on every user's jobs
  // What authenticated the call: "token <sha-256>" or "cert <CN>"; empty on
  // an open server. A stream keeps it to be closed if a reload revokes it.
  std::string credential;
};

class Accounts {
 public:
  // `token_file` empty: no tokens. `client_certificates`: the server verifies
  // client certificates (--tls-client-ca). Neither: open (anonymous admin).
  // Throws std::runtime_error naming the file and line when it does not parse.
  Accounts(std::string token_file, bool client_certificates);

  // Reads the token file again; on an error keeps what it had and throws.
  void reload();
  // Whether an identity still stands: its credential names the same account
  // (user and role) in the accounts loaded now.
  bool still_valid(const Identity& who) const;

  // The identity of a call, from its metadata and TLS peer; throws ServerError
  // (resolve.hpp) UNAUTHENTICATED or PERMISSION_DENIED.
  Identity identify(const grpc::ServerContextBase& context) const;

  bool open() const { return token_file_.empty() && !client_certificates_; }
  std::size_t size() const;  // accounts loaded

 private:
  struct Account {
    std::string user;
    bool admin = false;
  };
  struct Table {
    std::map<std::string, Account> tokens;  // by the token's SHA-256 (hex)
    std::map<std::string, Account> certs;   // by the certificate's CN
  };
  static std::shared_ptr<const Table> load(const std::string& path);

  std::string token_file_;
  bool client_certificates_;
  mutable std::mutex mu_;
  std::shared_ptr<const Table> table_;
};

// A user name as accounts have them: 1-64 bytes of letters, digits and
// . _ - @ (make-token and the token file's lines both check it). Empty when
// it is one, else what is wrong.
std::string user_name_error(const std::string& user);

// The token file may be changed by its owner alone (the server's user or
// root) and read by no other user: a file others could write could give them
// an admin account (as sshd's StrictModes refuses an authorized_keys file
// others may write). Reading by its group is allowed: a Kubernetes Secret is
// mounted owned by root, readable by the pod's fsGroup. Empty when the file
// passes, else the refusal, naming the file, its mode and what to do.
std::string token_file_permission_error(const std::string& path);

// SHA-256 of a token, as its line in the token file holds it.
std::string token_hash(const std::string& token);

// A new token: "gft_" and 64 hex digits from the kernel's random source.
std::string new_token();

}  // namespace granflow::server
