#!/usr/bin/env python3
"""Prints the flash and RAM use of a 32-bit ARM firmware ELF by section and checks it
against the STM32H743 (2 MiB flash at 0x08000000; 1 MiB SRAM in blocks, the largest the
512 KiB AXI SRAM).

usage: elf-sections.py [--board qemu-mps2-an500|stm32h743|qemu-mps3-an547] ELF

- qemu-mps2-an500 (default): the image is linked for QEMU (code at 0, data at
  0x20000000); its flash total must fit 2 MiB and its RAM total the largest block, so
  that what runs in QEMU also fits the chip. The stack (section .stack, at the bottom
  of RAM) is counted apart: on the chip it is in DTCM, and it must fit it.
- stm32h743: every allocated section must lie in one region of
  firmware/boards/stm32h743/memory.x, and each region's use must fit its size. The stack
  (section .stack) is at the bottom of DTCM, the small statics above it.
- qemu-mps3-an547 (Cortex-M55 in QEMU): the same for the regions of
  firmware/boards/qemu-mps3-an547/memory.x (ITCM, the 2 MiB SRAM of the model and map, the
  4 MiB SRAM of the data and the stack).

On every board it also checks that no function's stack frame is larger than the MPU guard
below the stack (the image's `STACK_GUARD_BYTES`, firmware/src/fault.rs), so that no frame
can step over the guard: the frames are read from the disassembly (`llvm-objdump`), the
largest immediate by which a function lowers `sp`; a function that lowers it by a register
(a frame of run-time size) fails the check.
"""
import re
import shutil
import struct
import subprocess
import sys

KIB = 1024
FLASH_BUDGET = 2048 * KIB
RAM_BLOCK_BUDGET = 512 * KIB
DTCM_BUDGET = 128 * KIB
# name, start, size: the STM32H743 memories (RM0433, memory map).
H743_REGIONS = [
    ("FLASH", 0x0800_0000, 2048 * KIB),
    ("AXI SRAM", 0x2400_0000, 512 * KIB),
    ("DTCM", 0x2000_0000, 128 * KIB),
    ("SRAM1", 0x3000_0000, 128 * KIB),
    ("SRAM2", 0x3002_0000, 128 * KIB),
    ("SRAM3", 0x3004_0000, 32 * KIB),
    ("SRAM4", 0x3800_0000, 64 * KIB),
    ("ITCM", 0x0000_0000, 64 * KIB),
]
# The QEMU mps3-an547 memories the firmware uses.
AN547_REGIONS = [
    ("ITCM", 0x0000_0000, 512 * KIB),
    ("SRAM", 0x0100_0000, 2048 * KIB),
    ("ISRAM", 0x2100_0000, 4096 * KIB),
]
REGIONS = {"stm32h743": H743_REGIONS, "qemu-mps3-an547": AN547_REGIONS}
SHT_NOBITS = 8
SHF_ALLOC = 2


SHT_SYMTAB = 2


def elf(path):
    """The file's bytes and its section headers (name, type, flags, addr, offset, size,
    link, info, addralign, entsize)."""
    data = open(path, "rb").read()
    if data[:4] != b"\x7fELF" or data[4] != 1:
        sys.exit(f"{path}: not a 32-bit ELF file")
    (shoff,) = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, _ = struct.unpack_from("<HHH", data, 0x2E)
    return data, [struct.unpack_from("<10I", data, shoff + i * shentsize) for i in range(shnum)]


def c_string(data, start):
    return data[start:data.index(b"\0", start)].decode()


def sections(path):
    data, headers = elf(path)
    (shstrndx,) = struct.unpack_from("<H", data, 0x32)
    strtab = headers[shstrndx][4]
    for name, typ, flags, addr, _, size, *_ in headers:
        if flags & SHF_ALLOC and size:
            yield c_string(data, strtab + name), typ, addr, size


def symbol_u32(path, wanted):
    """The 32-bit value stored at symbol `wanted` (from its section's bytes in the file),
    or None when the image has no such symbol."""
    data, headers = elf(path)
    for typ, offset, size, link in ((h[1], h[4], h[5], h[6]) for h in headers):
        if typ != SHT_SYMTAB:
            continue
        names = headers[link][4]
        for k in range(0, size, 16):
            name, value, _, _, _, shndx = struct.unpack_from("<IIIBBH", data, offset + k)
            if c_string(data, names + name) == wanted and shndx < len(headers):
                sec = headers[shndx]
                return struct.unpack_from("<I", data, sec[4] + value - sec[3])[0]
    return None


def objdump():
    """llvm-objdump: on the PATH, or rustup's llvm-tools component."""
    tool = shutil.which("llvm-objdump")
    if tool is None:
        sysroot = subprocess.run(["rustc", "--print", "sysroot"], capture_output=True, text=True)
        host = re.search(r"host: (\S+)", subprocess.run(["rustc", "-vV"], capture_output=True,
                                                        text=True).stdout)
        cand = f"{sysroot.stdout.strip()}/lib/rustlib/{host.group(1) if host else ''}/bin/llvm-objdump"
        tool = cand if shutil.which(cand) else None
    if tool is None:
        sys.exit("elf-sections.py: llvm-objdump not found (Debian package llvm, or "
                 "`rustup component add llvm-tools`)")
    return tool


FUNCTION = re.compile(r"^[0-9a-f]+ <(.+)>:$")
SP_BY_IMMEDIATE = re.compile(r"\bsub[a-z.]*\s+sp,\s*(?:sp,\s*)?#(0x[0-9a-f]+|\d+)")
SP_BY_REGISTER = re.compile(r"\bsub[a-z.]*\s+sp,\s*(?:sp,\s*)?(r\d+|lr|ip)\b")


def stack_frames(path):
    """(largest frame in bytes, its function, functions with run-time frames)."""
    out = subprocess.run([objdump(), "-d", "--no-show-raw-insn", path], capture_output=True,
                         text=True, check=True).stdout
    best, where, dynamic, function = 0, "?", [], "?"
    for line in out.splitlines():
        m = FUNCTION.match(line)
        if m:
            function = m.group(1)
            continue
        m = SP_BY_IMMEDIATE.search(line)
        if m and int(m.group(1), 0) > best:
            best, where = int(m.group(1), 0), function
        if SP_BY_REGISTER.search(line):
            dynamic.append(function)
    return best, where, dynamic


def region_of(regions, addr, size):
    for name, start, length in regions:
        if start <= addr and addr + size <= start + length:
            return name
    return None


def main(argv):
    board = "qemu-mps2-an500"
    if len(argv) == 3 and argv[0] == "--board":
        board, argv = argv[1], argv[2:]
    if len(argv) != 1 or board not in ("qemu-mps2-an500", "stm32h743", "qemu-mps3-an547"):
        sys.exit(__doc__)
    path = argv[0]
    used = {}
    failures = []
    regions = REGIONS.get(board)
    flash_key = {"stm32h743": "FLASH", "qemu-mps3-an547": "ITCM"}.get(board, "flash")
    print(f"{path} ({board})")
    print(f"{'section':<16}{'address':>12}{'bytes':>10}  where")
    for name, typ, addr, size in sections(path):
        if regions:
            where = region_of(regions, addr, size)
            if where is None:
                failures.append(f"section {name} at {addr:#x} ({size} B) is in no {board} region")
                where = "?"
        elif name == ".stack":
            where = "stack"
        else:
            where = "flash" if addr < 0x2000_0000 else "RAM"
        used[where] = used.get(where, 0) + size
        # An initialised RAM section (.data) also has its load image in flash.
        if typ != SHT_NOBITS and where not in (flash_key, "ITCM", "SRAM"):
            used[flash_key] = used.get(flash_key, 0) + size
            where += " (+ load image in flash)"
        print(f"{name:<16}{addr:>#12x}{size:>10}  {where}")
    if regions:
        for name, _, length in regions:
            n = used.get(name, 0)
            if n:
                print(f"{name:<9} {n:>8} B of {length // KIB:>4} KiB, {(length - n) / KIB:.0f} KiB free")
            if n > length:
                failures.append(f"{name}: {n} B over its {length // KIB} KiB")
    else:
        flash, ram, stack = used.get("flash", 0), used.get("RAM", 0), used.get("stack", 0)
        print(
            f"flash {flash} B ({flash / KIB:.0f} KiB of 2048), RAM {ram} B "
            f"({ram / KIB:.0f} KiB; STM32H743 largest block 512), stack {stack} B "
            f"({stack / KIB:.0f} KiB; STM32H743 DTCM 128)"
        )
        if flash > FLASH_BUDGET or ram > RAM_BLOCK_BUDGET or stack > DTCM_BUDGET:
            failures.append("the firmware does not fit the STM32H743 budget")
    guard = symbol_u32(path, "STACK_GUARD_BYTES")
    frame, function, dynamic = stack_frames(path)
    print(f"largest stack frame {frame} B ({frame / KIB:.1f} KiB, in {function}); "
          f"MPU guard below the stack {guard} B")
    if guard is None:
        failures.append("no STACK_GUARD_BYTES symbol in the image")
    elif frame > guard:
        failures.append(f"a stack frame of {frame} B ({function}) could step over the "
                        f"{guard} B stack guard")
    if dynamic:
        failures.append(f"stack frames of run-time size in {', '.join(sorted(set(dynamic)))}")
    if failures:
        sys.exit("FAILED: " + "; ".join(failures))


main(sys.argv[1:])
