#!/usr/bin/env python3
"""Adds up the counts of scripts/insn-count/insn_count.c by function.

usage: by-symbol.py COUNTS ELF [--top N] [--match TEXT] [--base HEX]

Reads the plugin's "ADDR INSTRUCTIONS" lines and the image's function symbols
(`llvm-nm`, or `nm`), attributes each block to the function whose range holds
its start address, and prints the functions by instructions, most first, with
their share of the total. `--match` keeps the functions whose (demangled) name
contains TEXT; `--base` is the address the image was loaded at (a position-independent
executable under qemu-user: 0x5500000000 on aarch64), subtracted from the counts'.
"""
import bisect
import shutil
import subprocess
import sys


def symbols(elf):
    nm = shutil.which("llvm-nm") or "nm"
    out = subprocess.run([nm, "--defined-only", "-n", "-S", "-C", elf],
                         capture_output=True, text=True, check=True).stdout
    syms = []
    for line in out.splitlines():
        parts = line.split(maxsplit=3)
        if len(parts) < 4 or parts[2] not in "tTwW":
            continue
        start, size = int(parts[0], 16) & ~1, int(parts[1], 16)
        syms.append((start, start + size, parts[3]))
    syms.sort()
    return syms


def main():
    args = sys.argv[1:]
    if len(args) < 2:
        sys.exit(__doc__)
    counts, elf = args[0], args[1]
    top = int(args[args.index("--top") + 1]) if "--top" in args else 30
    match = args[args.index("--match") + 1] if "--match" in args else None
    base = int(args[args.index("--base") + 1], 16) if "--base" in args else 0
    syms = symbols(elf)
    starts = [s[0] for s in syms]
    by = {}
    total = 0
    with open(counts) as f:
        for line in f:
            a, b = line.split()
            if a == "total":
                total = int(b)
                continue
            addr, n = int(a, 16) - base, int(b)
            i = bisect.bisect_right(starts, addr) - 1
            name = syms[i][2] if i >= 0 and addr < syms[i][1] else "?"
            by[name] = by.get(name, 0) + n
    rows = sorted(by.items(), key=lambda kv: -kv[1])
    if match:
        rows = [r for r in rows if match in r[0]]
    print(f"total {total}")
    for name, n in rows[:top]:
        print(f"{n:>14} {100 * n / max(total, 1):6.2f} %  {name}")


if __name__ == "__main__":
    main()
