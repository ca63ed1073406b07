#!/usr/bin/env bash
# Runs every test of the project on a fresh machine: installs what is missing, then
# formatting, lints, all workspace tests, the no_std builds for Cortex-M, the firmware
# and cat-int8's kernels (cat-int8/m7 on a Cortex-M7, cat-int8/m55 on a Cortex-M55) in
# QEMU, the bit-identity check of the tracker
# under qemu-aarch64, and a bounded fuzzing run of the map and model parsers
# (scripts/fuzz.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "installing what is missing"
for t in thumbv7em-none-eabihf thumbv8m.main-none-eabihf aarch64-unknown-linux-gnu; do
  rustup target list --installed | grep -qx "$t" || rustup target add "$t"
done
rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt
rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
need=()
command -v qemu-system-arm >/dev/null || need+=(qemu-system-arm)
command -v qemu-aarch64 >/dev/null || need+=(qemu-user)
command -v aarch64-linux-gnu-gcc >/dev/null || need+=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross)
# llvm-objdump: scripts/elf-sections.py reads the firmware's stack frames from its code.
command -v llvm-objdump >/dev/null || need+=(llvm)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi

step "cargo fmt --check"
cargo fmt --all -- --check
cargo fmt --manifest-path fuzz/Cargo.toml -- --check

step "minimum Rust versions: each crate's rust-version builds it (cargo +VERSION check)"
# The version a crate declares (its own rust-version, else the workspace's).
rust_version() { awk -F'"' '/^rust-version = /{print $2; exit}' "$1/Cargo.toml" Cargo.toml; }
msrv_check() {
  local v; v=$(rust_version "$1"); shift
  rustup run "$v" true 2>/dev/null || rustup toolchain install "$v" --profile minimal
  echo "rust $v: cargo check $*"
  CARGO_TARGET_DIR=target/msrv cargo +"$v" check -q "$@"
}
msrv_check tracker-core -p tracker-core
msrv_check cat-int8 -p cat-int8
msrv_check firmware/link -p firmware-link
msrv_check host-sim -p host-sim

step "cargo clippy --all-targets -- -D warnings (with the training code)"
cargo clippy --workspace --exclude firmware --exclude cat-int8-m7 --exclude cat-int8-m55 --all-targets --features host-sim/train -- -D warnings
(cd firmware && cargo clippy --release -- -D warnings)
(cd firmware && cargo clippy --release --no-default-features --features stm32h743 -- -D warnings)
(cd firmware && cargo clippy --release --no-default-features --features qemu-mps3-an547 --target thumbv8m.main-none-eabihf -- -D warnings)
(cd cat-int8/m7 && cargo clippy --release -- -D warnings)
(cd cat-int8/m55 && cargo clippy --release -- -D warnings)
cargo clippy -p cat-int8 --all-targets --features tract -- -D warnings

step "cargo test --workspace (with the training code)"
CAT_REQUIRE_QEMU=1 cargo test --workspace --exclude firmware --exclude cat-int8-m7 --exclude cat-int8-m55 --features host-sim/train

step "cat-int8 tract-linalg backend: kernels and conformance"
cargo test -p cat-int8 --features tract --test conformance --test kernels

step "no_std builds for thumbv7em-none-eabihf"
cargo build -p tracker-core -p cat-int8 --no-default-features --target thumbv7em-none-eabihf
# cat-int8's inline assembly is only compiled for this target: lint it here.
cargo clippy -p cat-int8 --no-default-features --target thumbv7em-none-eabihf -- -D warnings
# ... and the Helium assembly only for Armv8.1-M with MVE (the Cortex-M55).
RUSTFLAGS="-C target-cpu=cortex-m55" cargo clippy -p cat-int8 --no-default-features --target thumbv8m.main-none-eabihf -- -D warnings

step "firmware: release builds of the boards, memory use by section and the largest stack frame against the stack guard (the QEMU runs are in tests/tests/firmware.rs)"
(cd firmware && cargo build --release)
python3 scripts/elf-sections.py --board qemu-mps2-an500 target/thumbv7em-none-eabihf/release/firmware
(cd firmware && cargo build --release --no-default-features --features qemu-mps3-an547 --target thumbv8m.main-none-eabihf)
python3 scripts/elf-sections.py --board qemu-mps3-an547 target/thumbv8m.main-none-eabihf/release/firmware
# The STM32H743 image as flashed holds a keyframe map: here one from a 150-frame synthetic
# teach run (host-sim as built by the tests above).
teach=$(mktemp -d)
target/debug/host-sim synth --out "$teach" --scenes 1 --frames 150 --size 160x120 --conditions static --quiet
target/debug/host-sim map --dataset "$teach/scene_00/static" --cat models/micro --out "$teach/map.bin" --quiet
(cd firmware && CAT_FIRMWARE_MAP="$teach/map.bin" cargo build --release --no-default-features --features stm32h743)
python3 scripts/elf-sections.py --board stm32h743 target/thumbv7em-none-eabihf/release/firmware
rm -rf "$teach"

step "tracker bit identity: x86_64 vs aarch64 (qemu-aarch64)"
cargo build -q --release -p tracker-core --example track_room --features test-util
cargo build -q --release -p tracker-core --example track_room --features test-util --target aarch64-unknown-linux-gnu
native=$(target/release/examples/track_room)
cross=$(qemu-aarch64 -L /usr/aarch64-linux-gnu target/aarch64-unknown-linux-gnu/release/examples/track_room)
if [ "$native" != "$cross" ]; then
  echo "FAILED: poses differ between x86_64 and aarch64"
  diff <(echo "$native") <(echo "$cross") | head -20
  exit 1
fi
echo "$(echo "$native" | wc -l) poses bit-identical on x86_64 and aarch64"
echo "1 passed, 0 failed: cross-target bit identity"

step "cat-int8 under qemu-aarch64: known bytes of a seeded model, every backend vs the reference"
cargo test -p cat-int8 --target aarch64-unknown-linux-gnu --test model --test conformance

step "fuzz the map and model parsers (bounded)"
./scripts/fuzz.sh 60

step "all tests passed"
