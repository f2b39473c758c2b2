#!/usr/bin/env bash
# Installs the Debian 12 packages wetbed needs (only the missing ones), then
# configures and builds into build/. Idempotent: with everything present it
# only runs an incremental build.
#   scripts/setup.sh            install + configure + build
#   WETBED_BUILD_TYPE=Debug scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  build-essential cmake pkg-config
  libomp-dev                                # OpenMP (GCC's libgomp comes with g++; this covers clang)
  libgtest-dev googletest                   # tests
  libtomlplusplus-dev                       # scene and sweep files
  libhdf5-dev hdf5-tools                    # result files (h5dump for inspection)
  libeigen3-dev                            # pressure solver
  libfftw3-dev                              # spectral preconditioner of the pressure solver
  libssl-dev                                # SHA-256 (OpenSSL EVP): scene hashes, result checksums
  libsqlite3-dev sqlite3                    # server store
  nlohmann-json3-dev                        # JSON: sweep points (server), benchmark lines, the client's --json
  libcli11-dev                              # command lines of wetbed, wetbed-server, wetbed-worker, wetbed-bench (CLI11, header-only)
  libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc  # service
  gnuplot-nox                               # wetbed plot
  python3-grpcio python3-protobuf           # the Python package wetbed (build/python) and its tests
  python3-pandas                            # wetbed.Client.results_frame, tested end to end
  python3-h5py python3-numpy                # end-to-end tests compare result files
  openssl                                   # TLS tests make a self-signed certificate (they fail without it when CI is set)
  slurmctld slurmd slurm-client munge       # the Slurm test's private one-node cluster (tests/e2e/slurm.sh)
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  if [[ $(id -u) -ne 0 ]]; then SUDO=sudo; else SUDO=; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

build_type=${WETBED_BUILD_TYPE:-Release}
if [[ ! -f build/CMakeCache.txt ]]; then
  cmake -S . -B build -DCMAKE_BUILD_TYPE="$build_type"
fi
cmake --build build -j"$(nproc)"
