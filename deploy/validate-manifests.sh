#!/usr/bin/env bash
# Renders the Kubernetes manifests offline (kubectl kustomize deploy/k8s) and
# checks them offline: every object against the Kubernetes API schema and for
# unknown fields (npm kubernetes-models), then granflow's own rules (gRPC
# probes on 50051, the data directory on a persistent volume, known
# GRANFLOW_* settings with valid values, job threads = CPU request, grace
# period > shutdown deadline, Services that reach the pod); and the compose
# file (deploy/compose.yaml) with podman-compose's parser and the same
# settings rules. Exits non-zero on any invalid manifest.
#
# usage: deploy/validate-manifests.sh [KUSTOMIZE_DIR] [-o RENDERED.yaml]
#        deploy/validate-manifests.sh --file RENDERED.yaml   (check a file as is)
#        deploy/validate-manifests.sh --self-test   (shows that broken manifests fail)
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
dir="$here/k8s"
out=""
file=""
self_test=0
while [ $# -gt 0 ]; do
  case "$1" in
    -o) out=$2; shift 2 ;;
    --file) file=$2; shift 2 ;;
    --self-test) self_test=1; shift ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    -*) echo "validate-manifests.sh: unknown option '$1'" >&2; exit 2 ;;
    *) dir=$1; shift ;;
  esac
done

# Tools: kubectl (its built-in kustomize), node and npm.
if ! command -v kubectl >/dev/null || ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  bash "$root/scripts/setup.sh" deploy
fi
val="$here/k8s/validate"
# The validator's packages, exactly as package-lock.json pins them.
if [ ! -f "$val/node_modules/.package-lock.json" ] || \
   [ "$val/package-lock.json" -nt "$val/node_modules/.package-lock.json" ]; then
  (cd "$val" && npm ci --no-audit --no-fund --loglevel=error >/dev/null)
fi

check() {  # check RENDERED.yaml
  node "$val/validate.js" "$1" --config-cpp "$root/server/config.cpp"
}

render() {  # render DIR > stdout
  kubectl kustomize "$1"
}

if [ $self_test -eq 1 ]; then
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  render "$dir" > "$tmp/good.yaml"
  check "$tmp/good.yaml" >/dev/null || { echo "self-test: the manifests as they are do not pass" >&2; exit 1; }
  fails=0
  n=0
  # Each breakage must be caught (exit 1) for its reason: each line is a
  # description, a text the validator's messages must contain, and a sed
  # expression that breaks the rendered YAML.
  while IFS='|' read -r what expect expr; do
    [ -n "$what" ] || continue
    n=$((n + 1))
    sed -E -e "$expr" "$tmp/good.yaml" > "$tmp/bad.yaml"
    if cmp -s "$tmp/good.yaml" "$tmp/bad.yaml"; then
      echo "self-test: '$what' changed nothing (fix the test)" >&2; fails=$((fails + 1)); continue
    fi
    if msg=$(check "$tmp/bad.yaml" 2>&1); then
      echo "self-test: NOT caught: $what" >&2; fails=$((fails + 1))
    elif ! line=$(printf '%s\n' "$msg" | grep -F -m1 -- "$expect"); then
      echo "self-test: '$what' failed, but not with '$expect':" >&2
      printf '%s\n' "$msg" | sed 's/^/  /' >&2; fails=$((fails + 1))
    else
      echo "caught: $what -> ${line#invalid: }"
    fi
  done <<'CASES'
a probe's port as a string|readinessProbe/grpc/port: must be integer|/readinessProbe:/,/port:/s/port: 50051$/port: "50051"/
the readiness probe misspelt|readinesProbe: unknown field|s/readinessProbe:/readinesProbe:/
the liveness probe on the wrong port|livenessProbe/grpc/port: must be 50051, got 8080|/livenessProbe:/,/port:/s/port: 50051/port: 8080/
an HTTP probe instead of gRPC|livenessProbe: must be a grpc probe|/livenessProbe:/,/port: 50051/{s/grpc:/httpGet:/;s/^( +)port: 50051/\1path: \/healthz\n\1port: 50051/}
an unknown field in the claim template|volumeClaimTemplates/0/spec/resources/bogus: unknown field|s/^( +)storage: 50Gi$/\1storage: 50Gi\n        bogus: 1/
a misspelt server variable|GRANFLOW_THREAD_PER_JOB: not a setting of granflow-server|s/GRANFLOW_THREADS_PER_JOB/GRANFLOW_THREAD_PER_JOB/
a bad log level|GRANFLOW_LOG_LEVEL: value 'verbose'|s/GRANFLOW_LOG_LEVEL: info/GRANFLOW_LOG_LEVEL: verbose/
more job threads than CPUs|1 x 8 threads exceed the CPU request|s/GRANFLOW_THREADS_PER_JOB: "4"/GRANFLOW_THREADS_PER_JOB: "8"/
a grace period below the shutdown deadline|does not outlast GRANFLOW_SHUTDOWN_DEADLINE|s/terminationGracePeriodSeconds: 45/terminationGracePeriodSeconds: 10/
the data directory not on the volume|nothing mounted at the data directory|s#mountPath: /var/lib/granflow#mountPath: /data#
a Service that selects nothing|Service/granflow-server: /spec/selector: app.kubernetes.io/name=granflow-srv|/^kind: Service$/,/^---$/{/^  selector:$/,/^  [a-z]/s/name: granflow-server$/name: granflow-srv/}
a string where an integer belongs|startupProbe/failureThreshold: must be integer|s/failureThreshold: 30/failureThreshold: thirty/
a listen address on loopback|loopback only|s/GRANFLOW_LISTEN: 0.0.0.0:50051/GRANFLOW_LISTEN: 127.0.0.1:50051/
two replicas of the one journal|/spec/replicas: must be 1|s/^  replicas: 1$/  replicas: 2/
an unknown kind|unknown apiVersion/kind 'v1' 'Servic'|s/^kind: Service$/kind: Servic/
CASES
  echo "self-test: $((n - fails)) of $n broken manifests caught"
  [ $fails -eq 0 ]
  exit
fi

if [ -n "$file" ]; then
  check "$file"
  exit
fi
tmp=$(mktemp)
trap 'rm -f "$tmp"' EXIT
render "$dir" > "$tmp"
[ -n "$out" ] && cp "$tmp" "$out"
echo "rendered: kubectl kustomize ${dir#$root/} ($(kubectl version --client 2>/dev/null | grep -i kustomize || kubectl version --client --short 2>/dev/null | head -n1))"
check "$tmp"
