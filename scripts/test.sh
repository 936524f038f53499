#!/usr/bin/env bash
# The whole test suite on a fresh Debian machine: installs what the feature backends and the
# end-to-end tests need (you are root there), builds once per feature set, runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  export DEBIAN_FRONTEND=noninteractive
  # tmux: console end-to-end test; aravis-tools: the fake GigE Vision camera on loopback;
  # the -dev packages: the v4l (bindgen), aravis and iidc backends.
  apt-get update -qq
  apt-get install -y -qq tmux libclang-dev libaravis-dev libusb-1.0-0-dev aravis-tools \
    libdc1394-dev pkg-config >/dev/null
fi

# Default build: the Rust toolchain only.
cargo build --workspace --all-targets
cargo test --workspace --no-fail-fast
cargo build -p firmware-protocol --no-default-features

# Camera backends behind features, against what this machine has: the fake Aravis camera opened
# by its loopback address, libdc1394 enumeration with no camera, V4L2 mapping (device tests skip
# without /dev/video*).
cargo test --features "aravis iidc v4l" --lib device::camera
cargo test --features aravis --test camera_aravis --test console_devices
