#!/usr/bin/env bash
# The library tests on ARM (aarch64), cross-built and run under qemu-user emulation.
#
# The toolchain comes from Debian's packages: rustc-web (a current rustc) with the arm64
# standard library (libstd-rust-web-dev:arm64, through multiarch), the aarch64 cross gcc as
# linker, and qemu-user. Binaries are linked statically: dynamically linked Rust programs
# hang under this qemu-user here. On ARM every kernel takes the plain loops; the golden-bits
# test (crates/esrl-learn/tests/golden.rs) checks that training gives the same bits as on x86.
#
#   bash scripts/arm_tests.sh            # installs what is missing (apt-get, as root)
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET=aarch64-unknown-linux-gnu
if [ ! -d /usr/lib/rustlib/$TARGET ] || ! command -v qemu-aarch64 >/dev/null || ! command -v aarch64-linux-gnu-gcc >/dev/null; then
    echo "== installing the ARM cross toolchain from Debian's packages"
    dpkg --add-architecture arm64
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rustc-web libstd-rust-web-dev:arm64 \
        gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user >/dev/null
fi
# Under emulation the tests run in their short form (the native run takes the long ones).
unset ESRL_SLOW_TESTS
export ESRL_FUZZ_SECONDS=3
export RUSTC=/usr/bin/rustc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=qemu-aarch64
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUSTFLAGS="-C target-feature=+crt-static"
"$RUSTC" --version
echo "== cargo test on $TARGET under qemu-aarch64"
# Library tests and the integration tests that run no esrl binary (the command-line tests
# start the binary as a child process, which the emulator does not follow).
cargo test --release --target $TARGET --target-dir target/aarch64 \
    -p esrl-rng -p esrl-nn -p esrl-env -p esrl-check --lib --tests
cargo test --release --target $TARGET --target-dir target/aarch64 -p esrl-learn --lib --test golden --test checkpoint
