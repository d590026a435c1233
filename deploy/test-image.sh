#!/usr/bin/env bash
# Tests the granflow-server image end to end, with the client of the host's
# build (build-dp/client/granflow) talking to the container:
#
#   1. start the container (podman run) with a named volume for the data
#      directory, its port published on 127.0.0.1; time it until
#      `granflow health` says SERVING (the start-up time); the image's own
#      HEALTHCHECK (podman healthcheck run) says healthy; the server runs as
#      the image's non-root user, with a read-only root file system and no
#      capabilities (as deploy/k8s asks);
#   2. submit a reduced scene (deploy/quick-scene.json, the quick channel of
#      tests/server/harness.py) with a request id, watch it to the end,
#      fetch the result (the client checks its SHA-256);
#   3. submit a longer scene (deploy/long-scene.json) and, while it runs,
#      stop the container with SIGTERM (podman stop, timeout above the
#      server's 30 s shutdown deadline): it must exit 0 in time, having said
#      NOT_SERVING (and checkpointed the running job);
#   4. remove it and start a new container on the same volume: the job and its
#      result are still there (granflow get, list, fetch again: the same
#      SHA-256), and the same request id returns the same job; the long job
#      resumes from its checkpoint and succeeds (attempts 2);
#   5. deploy/compose.yaml with podman-compose: up, SERVING on the published
#      port, the compose health check healthy, stop (SIGTERM, exit 0), down.
#
# usage: deploy/test-image.sh [--build | --rebuild] [--keep] [--no-compose]
#   --build    build the image first (deploy/build-image.sh) if it is missing
#   --rebuild  build it in any case, from the tree as it is (buildah's layer
#              cache keeps what did not change): the test suite's way, so
#              that an image of an older tree is never the one tested
#   --keep   leave the container and volume behind (default: removed)
#   --no-compose  skip step 5
# env: GRANFLOW_IMAGE (default localhost/granflow:latest); GRANFLOW_CLIENT, the
#      host's client to test with (default: build-dp/client/granflow, built if
#      missing)
# Exit 0 when every check passed; each check prints one `ok`/`FAIL` line.
# (No `producer | grep -q`: with pipefail, grep's early exit fails the producer.)
set -uo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
IMAGE=${GRANFLOW_IMAGE:-localhost/granflow:latest}
NAME=granflow-image-test
VOLUME=granflow-image-test-data
STOP_TIMEOUT=45          # > the server's --shutdown-deadline (30 s)
build=0
keep=0
compose=1
for a in "$@"; do
  case "$a" in
    --build) build=1 ;;
    --rebuild) build=2 ;;
    --keep) keep=1 ;;
    --no-compose) compose=0 ;;
    -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
    *) echo "test-image.sh: unknown argument '$a'" >&2; exit 2 ;;
  esac
done
[ "$(id -u)" -eq 0 ] || { echo "test-image.sh: run as root (podman)" >&2; exit 2; }
# Without podman (scripts/setup.sh deploy installs it) the test fails, saying so.
command -v podman >/dev/null 2>&1 || bash "$root/scripts/setup.sh" deploy >/dev/null   || { echo "test-image.sh: no podman, and scripts/setup.sh deploy could not install it" >&2; exit 2; }

bash "$root/scripts/setup.sh" deploy >/dev/null
work=$(mktemp -d /var/tmp/granflow-image-test.XXXXXX)
trap 'rm -rf "$work"' EXIT

log() { echo "test-image: $*"; }
# podman, without the noise of a machine without systemd: podman 4.3 tries to
# set up a systemd timer for the image's HEALTHCHECK and logs that it cannot
# (the check itself runs with `podman healthcheck run`).
podman() {
  local rc
  command podman "$@" 2> "$work/podman.err"
  rc=$?
  grep -v 'unable to get systemd connection' "$work/podman.err" >&2
  return $rc
}
failures=0
ok() { log "ok   $*"; }
fail() { log "FAIL $*"; failures=$((failures + 1)); }
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", b - a }'; }

# The host's client.
client=${GRANFLOW_CLIENT:-$root/build-dp/client/granflow}
if [ -n "${GRANFLOW_CLIENT:-}" ] && [ ! -x "$client" ]; then
  echo "test-image.sh: GRANFLOW_CLIENT=$client is not an executable" >&2; exit 2
fi
if [ ! -x "$client" ]; then
  log "building the host's client in build-dp"
  cmake -S "$root" -B "$root/build-dp" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
  ninja -C "$root/build-dp" -j2 granflow >/dev/null
fi

if [ $build -eq 2 ]; then
  bash "$here/build-image.sh" || exit 1
elif ! podman image exists "$IMAGE"; then
  if [ $build -eq 1 ]; then
    bash "$here/build-image.sh" || exit 1
  else
    echo "test-image.sh: no image $IMAGE: run deploy/build-image.sh (or pass --build)" >&2
    exit 2
  fi
fi

PROJECT=granflow-image-test-compose
compose_down() {
  GRANFLOW_PORT=${cport:-50051} podman-compose -p "$PROJECT" -f "$here/compose.yaml" down -t "$STOP_TIMEOUT" -v >/dev/null 2>&1
}
cleanup() {
  [ $compose -eq 0 ] || compose_down
  if [ $keep -eq 0 ]; then
    podman rm -f -t 0 "$NAME" >/dev/null 2>&1
    podman volume rm -f "$VOLUME" >/dev/null 2>&1
  else
    log "kept container $NAME and volume $VOLUME"
  fi
  rm -rf "$work"
}
trap cleanup EXIT
# Leftovers of an earlier run.
podman rm -f -t 0 "$NAME" >/dev/null 2>&1
podman volume rm -f "$VOLUME" >/dev/null 2>&1
podman volume create "$VOLUME" >/dev/null

size=$(podman image inspect "$IMAGE" --format '{{.Size}}')
log "image $IMAGE: $size bytes ($(awk -v s="$size" 'BEGIN { printf "%.1f MB", s / 1e6 }'))"
hc=$(podman image inspect "$IMAGE" --format '{{if .Config.Healthcheck}}{{json .Config.Healthcheck.Test}}{{end}}' 2>/dev/null)
if [[ $hc == *health* ]]; then ok "image HEALTHCHECK: $hc"; else fail "image has no HEALTHCHECK ($hc)"; fi

# TLS and a token (deploy/make-secrets.sh), mounted as the image expects.
secrets="$work/secrets"
bash "$here/make-secrets.sh" --out "$secrets" >/dev/null
TLS=(--tls-ca "$secrets/tls/ca.crt" --token-file "$secrets/admin.token")

# Starts the container, waits until SERVING; sets $port and $startup.
start_container() {
  local t0 t1 i
  t0=$(now)
  # As locked down as the Kubernetes manifests: read-only root (tmpfs /tmp),
  # no capabilities, no privilege escalation.
  podman run -d --name "$NAME" --runtime runc \
    --ulimit nofile=16384:16384 --ulimit nproc=8192:8192 \
    --read-only --cap-drop ALL --security-opt no-new-privileges \
    --stop-timeout "$STOP_TIMEOUT" \
    -v "$VOLUME":/var/lib/granflow -p 127.0.0.1::50051 \
    -v "$secrets/tls:/etc/granflow/tls:ro" -v "$secrets/tokens:/etc/granflow/tokens:ro" \
    "$IMAGE" >/dev/null || return 1
  port=$(podman port "$NAME" 50051/tcp | head -n1 | sed 's/.*://')
  for i in $(seq 600); do
    if "$client" --timeout 1 "${TLS[@]}" health --server "127.0.0.1:$port" >/dev/null 2>&1; then
      t1=$(now)
      startup=$(elapsed "$t0" "$t1")
      return 0
    fi
    if [ "$(podman inspect "$NAME" --format '{{.State.Running}}')" != true ]; then
      podman logs "$NAME" | tail -n 20 >&2
      return 1
    fi
    sleep 0.1
  done
  return 1
}

G() { "$client" --server "127.0.0.1:$port" --timeout 10 "${TLS[@]}" "$@"; }

# ---------------------------------------------------------------------------
# 1. Start.
if start_container; then
  startup1=$startup
  ok "start-up: podman run -> SERVING in $startup s (port 127.0.0.1:$port)"
else
  fail "the container did not start serving"; exit 1
fi
if podman healthcheck run "$NAME" >/dev/null 2>&1; then
  ok "podman healthcheck run: healthy (the image's HEALTHCHECK, granflow health in the container)"
else
  fail "podman healthcheck run: not healthy"
fi
uid=$(podman top "$NAME" huser user | awk 'NR > 1 { print $1; exit }')
if [ "$(podman exec "$NAME" id -u)" = 10001 ]; then ok "runs as a non-root user (uid 10001, $uid)"; else fail "the server runs as uid $(podman exec "$NAME" id -u)"; fi

# ---------------------------------------------------------------------------
# 2. A job.
request="image-test-$(date +%s)-$$"
id=$(G submit "$here/quick-scene.json" --request-id "$request" --label image-test) \
  || { fail "submit"; exit 1; }
ok "submitted $id (request id $request)"
G watch "$id" > "$work/watch.txt" 2>&1
watch_rc=$?
[ $watch_rc -ne 0 ] || tail -n 1 "$work/watch.txt" | sed 's/^/test-image:      watch: /'
state=$(G get "$id" | awk '$1 == "state" { print $2 }')
if [ $watch_rc -eq 0 ] && [ "$state" = SUCCEEDED ]; then
  ok "job $id SUCCEEDED"
else
  fail "job $id ended $state (watch exit $watch_rc): $(G get "$id" | awk '$1 == "error" { $1 = ""; print; exit }')"
  podman exec "$NAME" head -n 2 "/var/lib/granflow/jobs/$id/engine.log" 2>/dev/null \
    | sed 's/^/test-image:      engine.log: /'
fi
sha1=""
if [ "$state" = SUCCEEDED ]; then
  if G fetch "$id" -o "$work/result-1.h5" > "$work/fetch1.txt"; then
    sha1=$(sha256sum "$work/result-1.h5" | cut -d' ' -f1)
    ok "fetched: $(cat "$work/fetch1.txt" | sed "s#$work/##")"
    server_sha=$(G get "$id" | awk '$1 == "result" { print $NF; exit }')
    [ -z "$server_sha" ] || [ "$server_sha" = "$sha1" ] \
      && ok "the download's sha256 is the journal's" || fail "download sha256 $sha1, journal $server_sha"
  else
    fail "fetch"
  fi
fi

# ---------------------------------------------------------------------------
# 3. Stop with SIGTERM, while a longer job (deploy/long-scene.json) runs.
long=$(G submit "$here/long-scene.json" --request-id "$request-long" --label image-test-long)
long_flow=0
for i in $(seq 600); do
  lstate=$(G get "$long" | awk '$1 == "state" { print $2 }')
  lprog=$(G get "$long" | awk '$1 == "progress" { $1 = ""; print }')
  case "$lstate" in QUEUED|RUNNING) ;; *) break ;; esac
  if [ "$lstate" = RUNNING ] && [[ $lprog =~ ^\ *flow ]]; then long_flow=1; break; fi
  sleep 0.2
done
if [ $long_flow -eq 1 ]; then
  ok "long job $long RUNNING before the stop:$(printf '%s' "$lprog" | tr -s ' ' | cut -c1-60)"
else
  fail "long job $long did not reach the flow while running (state $lstate)"
fi
t0=$(now)
podman stop -t "$STOP_TIMEOUT" "$NAME" >/dev/null
t1=$(now)
code=$(podman inspect "$NAME" --format '{{.State.ExitCode}}')
stop_s=$(elapsed "$t0" "$t1")
if [ "$code" = 0 ] && awk -v s="$stop_s" -v m="$STOP_TIMEOUT" 'BEGIN { exit !(s < m) }'; then
  ok "podman stop (SIGTERM): exited $code in $stop_s s"
else
  fail "podman stop: exit code $code after $stop_s s (a kill after $STOP_TIMEOUT s is 137)"
fi
podman logs "$NAME" > "$work/server-1.log" 2>&1
if grep -q "SIGTERM: not serving" "$work/server-1.log"; then
  ok "server log: $(grep -m1 'SIGTERM' "$work/server-1.log" | sed 's/^\[[^]]*\] //')"
else
  fail "the server's log does not show the SIGTERM shutdown"
fi
podman rm "$NAME" >/dev/null

# ---------------------------------------------------------------------------
# 4. A new container on the same volume.
if start_container; then
  ok "restart on the same volume: SERVING in $startup s"
else
  fail "the second container did not start serving"; exit 1
fi
state2=$(G get "$id" | awk '$1 == "state" { print $2 }')
[ "$state2" = "$state" ] && ok "granflow get $id after the restart: $state2" \
  || fail "after the restart the job is '$state2', was '$state'"
if G list --all | awk -v id="$id" '$1 == id { found = 1 } END { exit !found }'; then
  ok "granflow list after the restart: $(G list --all | awk -v id="$id" '$1 == id' | tr -s ' ')"
else
  fail "granflow list after the restart does not show $id"
fi
if [ $long_flow -eq 1 ]; then
  G watch "$long" > "$work/watch-long.txt" 2>&1
  lrc=$?
  lstate=$(G get "$long" | awk '$1 == "state" { print $2 }')
  lattempts=$(G get "$long" | awk '$1 == "attempts" { print $2 }')
  if [ $lrc -eq 0 ] && [ "$lstate" = SUCCEEDED ] && [ "${lattempts:-0}" -ge 2 ]; then
    ok "long job $long resumed after the restart and SUCCEEDED (attempts $lattempts)"
    # Its engine log: a checkpoint written in the first container's start,
    # and the second start resumed from it (not "starting afresh").
    podman exec "$NAME" cat "/var/lib/granflow/jobs/$long/engine.log" > "$work/long-engine.log" 2>/dev/null
    cp_line=$(awk '/^--- granflow-server: start 1 /{s=1} /^--- granflow-server: start 2 /{s=0} s && /checkpoint at step/ {l=$0} END {print l}' "$work/long-engine.log")
    if [ -n "$cp_line" ] && awk '/^--- granflow-server: start 2 /{s=1} s && /starting afresh/ {f=1} END {exit f}' "$work/long-engine.log"; then
      ok "long job: checkpointed on SIGTERM ($(printf '%s' "$cp_line" | sed 's/^\[[^]]*\] //; s/^\[[^]]*\] //')), resumed from it"
    else
      fail "long job: no checkpoint before the stop, or the second start began afresh (see its engine.log)"
    fi
    grep -q "job $long: stopped for the shutdown" "$work/server-1.log" \
      && ok "server log: $(grep -m1 "job $long: stopped for the shutdown" "$work/server-1.log" | sed 's/^\[[^]]*\] //; s/^\[[^]]*\] //')" \
      || fail "the first server's log does not show job $long stopped for the shutdown"
  else
    fail "long job $long after the restart: $lstate, attempts $lattempts (watch exit $lrc): $(G get "$long" | awk '$1 == "error" { $1 = ""; print; exit }')"
  fi
fi
id2=$(G submit "$here/quick-scene.json" --request-id "$request" --label image-test)
[ "$id2" = "$id" ] && ok "the same request id after the restart returns the same job" \
  || fail "the same request id after the restart returned '$id2', not '$id'"
if [ -n "$sha1" ]; then
  if G fetch "$id" -o "$work/result-2.h5" >/dev/null; then
    sha2=$(sha256sum "$work/result-2.h5" | cut -d' ' -f1)
    [ "$sha2" = "$sha1" ] && ok "fetched again after the restart: sha256 $sha2 (the same)" \
      || fail "the result changed across the restart: $sha1 -> $sha2"
  else
    fail "fetch after the restart"
  fi
fi
podman stop -t "$STOP_TIMEOUT" "$NAME" >/dev/null

# ---------------------------------------------------------------------------
# 5. The compose file.
if [ $compose -eq 1 ]; then
  cport=$(/usr/bin/python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  # compose.yaml mounts deploy/secrets: make them when they are not there.
  [ -f "$here/secrets/tokens/tokens" ] || bash "$here/make-secrets.sh" >/dev/null
  CTLS=(--tls-ca "$here/secrets/tls/ca.crt" --token-file "$here/secrets/admin.token")
  compose_down
  if GRANFLOW_PORT=$cport podman-compose -p "$PROJECT" -f "$here/compose.yaml" up -d > "$work/compose-up.txt" 2>&1; then
    serving=0
    for i in $(seq 300); do
      if "$client" --timeout 1 "${CTLS[@]}" health --server "127.0.0.1:$cport" >/dev/null 2>&1; then serving=1; break; fi
      sleep 0.1
    done
    cname=$(podman ps --filter label=io.podman.compose.project="$PROJECT" --format '{{.Names}}' | head -n1)
    if [ $serving -eq 1 ]; then ok "compose: $cname SERVING on 127.0.0.1:$cport"; else fail "compose: not serving on 127.0.0.1:$cport"; fi
    if [ -n "$cname" ] && podman healthcheck run "$cname" >/dev/null 2>&1; then
      ok "compose: its health check (granflow health) says healthy"
    else
      fail "compose: the health check of '$cname' is not healthy"
    fi
    limits=$(podman inspect "$cname" --format '{{.HostConfig.NanoCpus}} {{.HostConfig.Memory}}' 2>/dev/null)
    env_threads=$(podman exec "$cname" printenv GRANFLOW_THREADS_PER_JOB 2>/dev/null)
    ok "compose: cpus/memory $limits, GRANFLOW_THREADS_PER_JOB=$env_threads"
    # podman-compose 1.0.3 ignores stop_grace_period (and its `down` waits 1 s
    # unless told): stop with -t explicitly.
    podman-compose -p "$PROJECT" -f "$here/compose.yaml" stop -t "$STOP_TIMEOUT" >/dev/null 2>&1
    ccode=$(podman inspect "$cname" --format '{{.State.ExitCode}}' 2>/dev/null)
    [ "$ccode" = 0 ] && ok "compose: stop -t $STOP_TIMEOUT: exit 0" || fail "compose: stop: exit code '$ccode'"
    compose_down
  else
    fail "compose: podman-compose up failed: $(tail -n 3 "$work/compose-up.txt")"
  fi
fi

log "image size $size bytes; start-up $startup1 s (new volume), $startup s (restart on the volume)"
if [ $failures -eq 0 ]; then
  log "PASS"
  exit 0
fi
log "$failures check(s) FAILED"
exit 1
