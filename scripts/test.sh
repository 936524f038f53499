#!/usr/bin/env bash
# The whole test suite on a fresh Debian machine: installs what the feature backends and the
# end-to-end tests need (as root, unless BRUSHCAM_NO_APT=1), builds each feature set once in the
# test profile, runs every test. A test whose tool or fixture is missing fails; nothing is skipped.
set -euo pipefail
cd "$(dirname "$0")/.."

# What the tests need beyond the Rust toolchain, and why:
#   tmux             the console's end-to-end tests (console_tmux, crash_console) drive it in tmux
#   aravis-tools     arv-fake-gv-camera-0.8, the fake GigE Vision camera on loopback (--features aravis)
#   libaravis-dev    the aravis backend links libaravis-0.8 (--features aravis)
#   libusb-1.0-0-dev needed by libaravis-dev's pkg-config file
#   libdc1394-dev    the iidc backend (--features iidc)
#   libclang-dev     bindgen, for the v4l backend's bindings (--features v4l)
#   pkg-config       finds the libraries above
PACKAGES=(tmux aravis-tools libaravis-dev libusb-1.0-0-dev libdc1394-dev libclang-dev pkg-config)

if [ "${BRUSHCAM_NO_APT:-0}" = 1 ]; then
  echo "test.sh: BRUSHCAM_NO_APT=1: installing nothing; the tests need: ${PACKAGES[*]}"
elif [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "test.sh: apt-get install ${PACKAGES[*]} (on Debian 12 about 50 packages with dependencies, 74 MB download, 431 MB on disk); set BRUSHCAM_NO_APT=1 to install nothing"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${PACKAGES[@]}" >/dev/null
else
  echo "test.sh: not root or no apt-get: installing nothing; the tests need: ${PACKAGES[*]}"
fi

# Default features: the Rust toolchain only. One build in the test profile (every target,
# benches included so that they keep compiling), then the run, which reuses it.
cargo test --workspace --all-targets --no-run
cargo test --workspace --no-fail-fast
cargo build -p firmware-protocol --no-default-features

# Camera backends behind features, one build of the feature set for both runs: the fake Aravis
# camera opened by its loopback address, libdc1394 enumeration with no camera, V4L2 mapping (the
# real-device test is #[ignore]d: it needs a /dev/video* device).
FEATURES="aravis iidc v4l"
cargo test --features "$FEATURES" --lib --test camera_aravis --test console_devices --no-run
cargo test --features "$FEATURES" --lib device::camera
cargo test --features "$FEATURES" --test camera_aravis --test console_devices
