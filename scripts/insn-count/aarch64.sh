#!/usr/bin/env bash
# Instructions per CAT frame and per multiply-accumulate of cat-int8's backends on aarch64
# (the optimised backend's NEON code), counted under qemu-aarch64 by the TCG plugin in this
# folder: each backend runs the shipped micro CAT once and eleven times
# (cat-int8/examples/frames.rs), and the difference over ten is one frame's instructions
# (setup, loading and the first run's one-off costs drop out).
#
# usage: scripts/insn-count/aarch64.sh [BACKEND...]   (default: reference fast dsp mve)
# Needs qemu-aarch64, gcc, the aarch64-unknown-linux-gnu target and its cross linker, as
# scripts/test-all.sh installs them.
set -euo pipefail
cd "$(dirname "$0")/../.."
plugin=$(mktemp -d)/insn_count.so
gcc -shared -fPIC -O2 -o "$plugin" scripts/insn-count/insn_count.c
cargo build -q --release -p cat-int8 --example frames --target aarch64-unknown-linux-gnu
bin=target/aarch64-unknown-linux-gnu/release/examples/frames
blob=models/micro/model.cat8
macs=16058976
count() {
  local out
  out=$(mktemp)
  qemu-aarch64 -L /usr/aarch64-linux-gnu -plugin "$plugin,out=$out" "$bin" "$blob" "$1" "$2" >/dev/null
  head -1 "$out" | cut -d' ' -f2
  rm -f "$out"
}
echo "micro CAT on aarch64 (qemu-aarch64, instructions counted; $macs MACs per frame):"
for b in "${@:-reference fast dsp mve}"; do
  for backend in $b; do
    one=$(count "$backend" 1)
    eleven=$(count "$backend" 11)
    per=$(( (eleven - one) / 10 ))
    awk -v b="$backend" -v p="$per" -v m="$macs" \
      'BEGIN { printf "%-10s %8.2f M instructions per frame, %5.2f per MAC\n", b, p / 1e6, p / m }'
  done
done
