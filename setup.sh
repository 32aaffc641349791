#!/usr/bin/env bash
# Sets up a fresh Debian 12 machine for fusiond and builds it into ./build.
#   bash setup.sh            install missing Debian packages (as root), configure, build
# Environment: BUILD_DIR (default build), BUILD_TYPE (default Release), JOBS (default nproc).
set -euo pipefail
cd "$(dirname "$0")"

# Every Debian package the build, the tests and the benchmarks need.
packages=(
  build-essential cmake ninja-build pkg-config python3 python3-yaml
  libvulkan-dev mesa-vulkan-drivers glslang-tools vulkan-validationlayers vulkan-tools
  libopenmesh-dev libusb-1.0-0-dev libcpp-httplib-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libeigen3-dev libsqlite3-dev libpng-dev libjpeg62-turbo-dev
  libpq-dev   # the PostgreSQL record store (fusiond --store postgresql://...)
  libcurl4-openssl-dev  # the S3 blob store (fusiond --blobs s3://...): HTTP and libcrypto
  postgresql  # initdb/pg_ctl for the tests' throwaway clusters (run as its `postgres` user)
  chromium
  clang libclang-rt-14-dev  # the libFuzzer targets (tests/fuzz)
  python3-open3d  # the benchmarks' peer (tests/bench), run with /usr/bin/python3
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# The dashboard's npm packages (three.js) need npm; a Node.js from elsewhere that brings its own
# npm is fine.
command -v npm >/dev/null || missing+=(nodejs npm)
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  if [[ $(id -u) -ne 0 ]]; then
    echo "setup: these Debian packages are missing and installing them needs root: ${missing[*]}" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The dashboard's JavaScript packages, pinned by server/web/package-lock.json, into
# server/web/node_modules (fusiond serves them under /vendor/): only when missing or when the
# lock file changed since the last install.
web=server/web
stamp=$web/node_modules/.fusiond-lock.sha256
lock_sum=$(sha256sum "$web/package-lock.json" | cut -d' ' -f1)
if [[ ! -f $stamp || $(cat "$stamp") != "$lock_sum" ]]; then
  echo "setup: npm ci --prefix $web"
  npm ci --prefix "$web" --no-audit --no-fund
  echo "$lock_sum" >"$stamp"
fi

# s3rver, the S3-protocol server the S3 blob store's tests run against, pinned by
# tests/s3/package-lock.json (the tests skip where it is missing).
s3=tests/s3
stamp=$s3/node_modules/.fusiond-lock.sha256
lock_sum=$(sha256sum "$s3/package-lock.json" | cut -d' ' -f1)
if [[ ! -f $stamp || $(cat "$stamp") != "$lock_sum" ]]; then
  echo "setup: npm ci --prefix $s3"
  npm ci --prefix "$s3" --no-audit --no-fund
  echo "$lock_sum" >"$stamp"
fi

build_dir=${BUILD_DIR:-build}
cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-Release}"
cmake --build "$build_dir" -j "${JOBS:-$(nproc)}"
