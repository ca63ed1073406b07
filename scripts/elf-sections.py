#!/usr/bin/env python3
"""Prints the flash and RAM use of a 32-bit ARM ELF by section, and checks it against the
STM32H743 budget (2 MiB flash; 1 MiB SRAM, the largest contiguous block 512 KiB)."""
import struct
import sys

FLASH_BUDGET = 2 * 1024 * 1024
RAM_BLOCK_BUDGET = 512 * 1024

path = sys.argv[1]
data = open(path, "rb").read()
if data[:4] != b"\x7fELF" or data[4] != 1:
    sys.exit(f"{path}: not a 32-bit ELF file")
shoff, = struct.unpack_from("<I", data, 0x20)
shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
sections = [struct.unpack_from("<IIIIIIIIII", data, shoff + i * shentsize) for i in range(shnum)]
strtab = sections[shstrndx]
def name(off):
    start = strtab[4] + off
    return data[start:data.index(b"\0", start)].decode()
flash = ram = 0
print(f"{'section':<16}{'address':>12}{'bytes':>10}  where")
for s in sections:
    n, typ, flags, addr, _, size = name(s[0]), s[1], s[2], s[3], s[4], s[5]
    if not flags & 0x2 or size == 0:  # SHF_ALLOC
        continue
    in_flash = typ != 8 and addr < 0x2000_0000  # SHT_NOBITS (.bss) is RAM only
    in_ram = addr >= 0x2000_0000
    where = "flash" if in_flash else "RAM"
    if in_flash:
        flash += size
    if in_ram:
        ram += size
    print(f"{n:<16}{addr:>#12x}{size:>10}  {where}")
print(f"flash {flash} B ({flash / 1024:.0f} KiB of 2048), RAM {ram} B ({ram / 1024:.0f} KiB; STM32H743 largest block 512)")
if flash > FLASH_BUDGET or ram > RAM_BLOCK_BUDGET:
    sys.exit("FAILED: the firmware does not fit the STM32H743 budget")
