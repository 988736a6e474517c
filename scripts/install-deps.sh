#!/usr/bin/env bash
# Installs mirrorcal's build dependencies from Debian 12 packages, by name.
# Idempotent: packages already present are skipped, and nothing runs when all are there.
# chromium renders the calibration report's page in its test (headless; skipped without it).
# Uses apt-get directly as root, sudo apt-get otherwise. Never waits for input.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config
  libeigen3-dev libceres-dev libpcl-dev libflann-dev
  libnlopt-dev libnlopt-cxx-dev
  libyaml-cpp-dev libcli11-dev nlohmann-json3-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  python3-matplotlib python3-numpy python3-yaml python3-pytest
  python3-rosbag python3-sensor-msgs
  python3-dev pybind11-dev
  # the fuzz preset (fuzz/, docs/fuzzing.md): clang, libFuzzer's runtime, llvm-symbolizer
  clang-14 libclang-rt-14-dev llvm-14
  # the calibration report's render check (docs/report.md): headless Chromium
  chromium
)
# Test-only packages: never a library dependency. python3-open3d writes the clouds of the
# Open3D round-trip tests (cloud_formats_test, cli.open3d_capture), which skip without it.
# MIRRORCAL_NO_TEST_DEPS=1 leaves them out.
TEST_PACKAGES=(
  python3-open3d
)
if [ "${MIRRORCAL_NO_TEST_DEPS:-0}" != 1 ]; then
  PACKAGES+=("${TEST_PACKAGES[@]}")
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present" >&2
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
