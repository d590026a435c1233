#!/usr/bin/env bash
# Installs the Debian 12 packages granflow needs to build, test and run.
# Idempotent: packages already installed are skipped, and apt is not touched
# at all when nothing is missing. Run as root (or with sudo available).
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libspdlog-dev libfmt-dev
  libhdf5-dev hdf5-tools
  libprotobuf-dev protobuf-compiler
  libgrpc++-dev protobuf-compiler-grpc
  libsqlite3-dev libssl-dev
  procps  # pgrep, for the server tests
  # One run over MPI ranks (GRANFLOW_MPI; tests/mpi under mpiexec).
  libopenmpi-dev openmpi-bin
  openssl  # certificates made at test time (server_identity), deploy/make-secrets.sh
  # The fuzz test (scripts/fuzz.sh): clang with libFuzzer and the sanitizers'
  # runtimes; OpenMP for clang (the engine links it).
  clang libclang-rt-14-dev libomp-14-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  # A single-node Slurm for the Slurm executor's tests (tests/slurm: the test
  # starts its own munged, slurmctld and slurmd in a temporary directory).
  munge slurmctld slurmd slurm-client
  python3 python3-numpy python3-scipy python3-h5py python3-matplotlib
  # The Python package (client/python) and its tests: gRPC, protobuf, xarray
  # (with pandas) for load(), tqdm for the progress bar, pytest.
  python3-grpcio python3-protobuf python3-xarray python3-tqdm python3-pytest
  # pip install ./client/python in a virtual environment (tests/python/package_check.sh).
  python3-venv python3-pip
  # The browser view (granflow-view) and its test in headless Chromium.
  python3-aiohttp chromium chromium-driver python3-selenium
  # ParaView and its pvpython (python3-paraview), for the test that opens the
  # XDMF sidecar with ParaView's legacy XDMF reader; runs headless.
  paraview python3-paraview
)
# Extra groups, asked for by name: `setup.sh peers` (the codes the peer
# benchmark compares against); `setup.sh deploy` (deploy/: the container
# image without a Docker engine, podman/buildah as root; kubectl for
# `kubectl kustomize` and Node.js/npm for the manifest validation, each only
# when none is on PATH already).
for extra in "$@"; do
  case "$extra" in
    peers) packages+=(lammps liggghts openmpi-bin time) ;;
    deploy)
      packages+=(podman buildah runc conmon debootstrap fuse-overlayfs slirp4netns uidmap podman-compose
                 containernetworking-plugins git ca-certificates)
      command -v kubectl >/dev/null 2>&1 || packages+=(kubernetes-client)
      command -v node >/dev/null 2>&1 && command -v npm >/dev/null 2>&1 || packages+=(nodejs npm)
      ;;
    *) echo "setup.sh: unknown package group '$extra' (known: peers, deploy)" >&2; exit 2 ;;
  esac
done

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "setup: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
