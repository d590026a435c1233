#!/usr/bin/env bash
# Makes what the server needs to serve other machines, for compose and the
# image test (deploy/secrets/, not committed):
#   secrets/tls/ca.crt, ca.key     a CA of your own (clients trust ca.crt: --tls-ca)
#   secrets/tls/tls.crt, tls.key   the server's certificate, for localhost,
#                                  127.0.0.1 and the names given as arguments
#   secrets/tokens/tokens          the token file (hashed tokens)
#   secrets/admin.token            an admin's token (granflow --token-file)
# For Kubernetes, the same files become Secrets:
#   kubectl create secret tls granflow-server-tls --cert=secrets/tls/tls.crt --key=secrets/tls/tls.key
#   kubectl create secret generic granflow-server-tokens --from-file=tokens=secrets/tokens/tokens
# usage: deploy/make-secrets.sh [--out DIR] [DNS_NAME ...]   (default DIR: deploy/secrets)
# The token is made as `granflow-server make-token` makes one ("gft_" and 64
# random hex digits; its line holds its SHA-256), with openssl and sha256sum,
# so that no build is needed.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out="$here/secrets"
if [ "${1:-}" = --out ]; then out=$2; shift 2; fi
mkdir -p "$out/tls" "$out/tokens"
san="DNS:localhost,IP:127.0.0.1"
for name in "$@"; do san="$san,DNS:$name"; done
openssl req -x509 -newkey rsa:3072 -nodes -days 3650 -subj "/CN=granflow CA" \
  -keyout "$out/tls/ca.key" -out "$out/tls/ca.crt" 2>/dev/null
openssl req -newkey rsa:3072 -nodes -subj "/CN=granflow-server" \
  -keyout "$out/tls/tls.key" -out "$out/tls/tls.csr" 2>/dev/null
printf 'subjectAltName=%s\n' "$san" > "$out/tls/ext.cnf"
openssl x509 -req -in "$out/tls/tls.csr" -CA "$out/tls/ca.crt" -CAkey "$out/tls/ca.key" \
  -CAcreateserial -days 825 -extfile "$out/tls/ext.cnf" -out "$out/tls/tls.crt" 2>/dev/null
rm -f "$out/tls/tls.csr" "$out/tls/ext.cnf" "$out/tls/ca.srl"
# The container runs as uid 10001: the key and the token file are its, owner
# only, through the bind mount (the server refuses a token file others may
# read or change; in Kubernetes the Secret's mode 0440 and fsGroup).
chown 10001:10001 "$out/tls/tls.key" 2>/dev/null || echo "make-secrets: cannot chown to uid 10001 (not root): the container cannot read the key" >&2
chmod 0600 "$out/tls/tls.key"
token="gft_$(openssl rand -hex 32)"
printf '%s\n' "$token" > "$out/admin.token"
printf 'token %s admin admin\n' "$(printf '%s' "$token" | sha256sum | cut -d' ' -f1)" > "$out/tokens/tokens"
chown 10001:10001 "$out/tokens/tokens" 2>/dev/null || echo "make-secrets: cannot chown to uid 10001 (not root): the container cannot read the token file" >&2
chmod 0600 "$out/tokens/tokens"
chmod 0600 "$out/admin.token" "$out/tls/ca.key"
echo "make-secrets: $out (ca.crt, tls.crt for $san; tokens; admin.token)"
