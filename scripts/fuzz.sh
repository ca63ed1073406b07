#!/usr/bin/env bash
# Fuzzes the keyframe map parser, the int8 model blob parser and the float model parser
# with cargo-fuzz
# (libFuzzer, AddressSanitizer, debug assertions) for a bounded time each:
#   ./scripts/fuzz.sh [SECONDS]     (default 60 s per target)
# Installs the nightly toolchain (falling back to the default toolchain with
# RUSTC_BOOTSTRAP=1 where nightly cannot be installed) and cargo-fuzz when missing,
# writes the seed corpus (fuzz/examples/seeds.rs) into fuzz/corpus/, builds the
# targets and runs each one.
# Fails on any crash; the crashing input is kept in fuzz/artifacts/TARGET/ and can be
# replayed with `cargo +nightly fuzz run TARGET fuzz/artifacts/TARGET/crash-...`.
set -euo pipefail
cd "$(dirname "$0")/.."

secs=${1:-60}
targets=(map_view model_blob float_model)
step() { printf '\n==> %s\n' "$*"; }
t0=$SECONDS

step "fuzz: installing what is missing"
fuzz=(cargo +nightly fuzz)
if ! rustup toolchain list | grep -q '^nightly' \
  && ! rustup toolchain install nightly --profile minimal; then
  # cargo-fuzz needs rustc's -Z flags (sanitizers, coverage instrumentation).
  echo "no nightly toolchain: using the default one with RUSTC_BOOTSTRAP=1"
  fuzz=(cargo fuzz)
  export RUSTC_BOOTSTRAP=1
fi
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
echo "tools ready ($((SECONDS - t0)) s)"

step "fuzz: seed corpus"
t=$SECONDS
cargo run -q --manifest-path fuzz/Cargo.toml --no-default-features --example seeds -- fuzz/corpus
echo "($((SECONDS - t)) s)"

step "fuzz: building ${targets[*]}"
t=$SECONDS
for target in "${targets[@]}"; do
  "${fuzz[@]}" build "$target"
done
echo "built ($((SECONDS - t)) s)"

mkdir -p fuzz/artifacts
passed=0
for target in "${targets[@]}"; do
  step "fuzz: $target for $secs s"
  log="fuzz/artifacts/$target.log"
  if "${fuzz[@]}" run "$target" -- -max_total_time="$secs" -timeout=10 \
    -rss_limit_mb=2048 -malloc_limit_mb=512 -print_final_stats=1 >"$log" 2>&1; then
    grep -E '^#[0-9]+[[:space:]]+DONE|^stat::(number_of_executed_units|new_units_added|peak_rss_mb)' "$log" || true
    passed=$((passed + 1))
  else
    tail -n 40 "$log" | cut -c1-300
    grep -m1 -A3 'panicked at' "$log" | cut -c1-300 || true
    echo "FAILED: fuzz target $target crashed (log: $log, input: fuzz/artifacts/$target/)"
    exit 1
  fi
done
echo "fuzzing took $((SECONDS - t0)) s"
echo "$passed passed, 0 failed: fuzz targets (${secs} s each)"
