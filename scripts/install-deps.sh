#!/usr/bin/env bash
# Installs every Debian 12 package that FDPE's build, tests, demo and benchmarks need; with
# --live also those of the live deployment tests (`make test-live`: a Docker engine,
# docker-compose, debootstrap, systemd-nspawn), with --fuzz those of the fuzzers (`make fuzz`,
# docs/fuzzing.md: clang with its libFuzzer and sanitizer runtimes). Idempotent and silent when
# everything is already present. As root it runs apt-get; otherwise it prints the exact command
# to run.
set -euo pipefail
LIVE=0
FUZZ=0
case "${1:-}" in
  --live) LIVE=1 ;;
  --fuzz) FUZZ=1 ;;
  "") ;;
  *) echo "install-deps: unknown option $1 (usage: install-deps.sh [--live|--fuzz])" >&2; exit 2 ;;
esac

PACKAGES=(
  build-essential cmake make pkg-config  # g++-12 brings libasan8, libubsan1, libtsan2 (make test-asan, test-tsan)
  libeigen3-dev
  libfastrtps-dev libfastcdr-dev fastddsgen fastdds-tools  # fastdds-tools: fast-discovery-server
  libyaml-cpp-dev libspdlog-dev libfmt-dev
  libcli11-dev nlohmann-json3-dev
  libssl-dev
  openssl bc  # openssl: the revocation test signs an expired CRL with `openssl ca`; bc: make secure-starts
  libhdf5-dev  # scenario.kind dataset: HDF5 logs (Minari layout)
  libsystemd-dev systemd
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  gnuplot-nox
  python3 python3-numpy python3-h5py python3-yaml  # the dataset tests: logs written with h5py, theta checked with numpy
  procps iproute2 nftables  # network namespaces as hosts, packet loss (fdpe-swarm up --hosts, tests)
  docker-compose  # `docker-compose config` checks the generated compose files (no engine needed)
  dpkg-dev lintian help2man  # make package (CPack DEB, dpkg-shlibdeps), the manual pages, the lintian check
  universal-ctags  # scripts/longest-functions.sh (docs/architecture.md)
)
[ "$LIVE" = 1 ] && PACKAGES+=(docker.io debootstrap systemd-container)
# clang: clang++ (clang-14 on Debian 12); libclang-rt-14-dev: libFuzzer and the ASan/UBSan runtimes
[ "$FUZZ" = 1 ] && PACKAGES+=(clang libclang-rt-14-dev)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

[ ${#missing[@]} -eq 0 ] && exit 0

cmd=(apt-get install -y --no-install-recommends "${missing[@]}")
if [ "$(id -u)" -ne 0 ]; then
  echo "install-deps: missing packages: ${missing[*]}" >&2
  echo "install-deps: run: sudo apt-get update && sudo ${cmd[*]}" >&2
  exit 1
fi
echo "install-deps: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
"${cmd[@]}" -qq >/dev/null
