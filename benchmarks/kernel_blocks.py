"""Where a PoCL kernel's own instructions go: callgrind's per-instruction counts of one
function, grouped into basic blocks, with each block's disassembly.

perf attributes a kernel's time to ``_pocl_kernel_NAME_workgroup`` and its out-of-line
callees, but PoCL's binaries carry no line table for the kernel body itself, so perf
and callgrind cannot say which source the work-group function's own instructions come
from. Counting them per basic block and reading the hot blocks' disassembly can: this
is how 460b4cc found the plain PT spatial kernel copying two 192-byte vertices onto the
stack per neighbour for a call that returned at once (benchmarks/HISTORY.md, "PT reuse
without by-value copies"). Counts are instructions, not time: a block of divisions or
cache misses costs more per instruction than one of moves.

First record one kernel's work-group function (and what it calls) under callgrind,
single-threaded, at a small size:

    POCL_MAX_PTHREAD_COUNT=1 valgrind --tool=callgrind --dump-instr=yes \\
        --collect-atstart=no '--toggle-collect=_pocl_kernel_pt_spatial_workgroup*' \\
        --callgrind-out-file=/tmp/cg.out python SCRIPT   # renders a few frames at 128x128

then

    python benchmarks/kernel_blocks.py /tmp/cg.out _pocl_kernel_pt_spatial_workgroup --top 12 --disasm

A block here is a run of consecutive instructions executed equally often (a straight
line of code); its ``count`` is how many times it ran (per pixel, per neighbour, ...:
compare with the number of work-items). The object file for ``--disasm`` is the one
callgrind names for the function (PoCL's cached ``.so``); ``objdump`` must be on PATH.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

_NAMED = re.compile(r"^(c?fn|c?ob)=\((\d+)\)(?: (.*))?$")


def _position(field: str, last: int) -> int:
    """A callgrind instruction position: absolute (0x...), relative (+N / -N) or '*' (same)."""
    if field == "*":
        return last
    if field[0] in "+-":
        step = int(field[1:], 16) if field[1:].startswith("0x") else int(field[1:])
        return last + step if field[0] == "+" else last - step
    return int(field, 16) if field.startswith("0x") else int(field)


def instruction_counts(path: Path, function: str) -> tuple[Counter, str | None]:
    """Self instruction counts per address of ``function`` (calls' inclusive costs left
    out), and the object file callgrind names for it."""
    names: dict[tuple[str, str], str] = {}
    counts: Counter = Counter()
    fn = ob = obj = None
    addr = 0
    skip_next = False
    with open(path, errors="replace") as f:
        head = ""
        for line in f:
            if line.startswith("positions:"):
                head = line
                break
        if "instr" not in head:
            raise SystemExit(f"{path}: no instruction positions (record with valgrind --dump-instr=yes)")
        for raw in f:
            line = raw.rstrip("\n")
            m = _NAMED.match(line)
            if m:
                kind, key, name = m.groups()
                if name:
                    names[(kind.lstrip("c"), key)] = name
                name = names.get((kind.lstrip("c"), key))
                if kind == "fn":
                    fn = name
                    if fn == function and obj is None:
                        obj = ob
                elif kind == "ob":
                    ob = name
                continue
            if line.startswith("calls="):
                skip_next = True  # the next cost line is the call's inclusive cost
                continue
            if not line or line[0] not in "0123456789+-*":
                continue
            fields = line.split()
            addr = _position(fields[0], addr)
            if skip_next:
                skip_next = False
                continue
            if fn == function and len(fields) >= 3:
                counts[addr] += int(fields[2])
    return counts, obj


def basic_blocks(counts: Counter, gap: int = 16) -> list[tuple[int, int, int, int, int]]:
    """(first, last address, instructions, times run, instructions executed) per run of
    consecutive addresses (at most ``gap`` bytes apart) with equal counts."""
    blocks: list[list[int]] = []
    for a, c in sorted(counts.items()):
        if blocks and a - blocks[-1][1] <= gap and blocks[-1][3] == c:
            blocks[-1][1] = a
            blocks[-1][2] += 1
            blocks[-1][4] += c
        else:
            blocks.append([a, a, 1, c, c])
    return [tuple(b) for b in blocks]


def disassembly(obj: str, first: int, last: int) -> str:
    """The instructions at first .. last (last is where the block's last one starts: x86
    instructions are at most 15 bytes, so objdump reads to last + 16 and the lines after
    it are dropped)."""
    out = subprocess.run(["objdump", "-d", "--no-show-raw-insn", f"--start-address={first:#x}",
                          f"--stop-address={last + 16:#x}", obj], capture_output=True, text=True, check=True).stdout
    lines = [(int(m.group(1), 16), l) for l in out.splitlines() if (m := re.match(r"^\s+([0-9a-f]+):", l))]
    return "\n".join(l for a, l in lines if a <= last)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("callgrind_out", type=Path, help="callgrind output recorded with --dump-instr=yes")
    ap.add_argument("function", help="e.g. _pocl_kernel_pt_spatial_workgroup")
    ap.add_argument("--top", type=int, default=12, help="blocks to list (most instructions executed first)")
    ap.add_argument("--disasm", action="store_true", help="print each listed block's disassembly")
    a = ap.parse_args(argv)
    if not a.callgrind_out.is_file():
        print(f"kernel_blocks: {a.callgrind_out}: no such file", file=sys.stderr)
        return 2
    counts, obj = instruction_counts(a.callgrind_out, a.function)
    total = sum(counts.values())
    if not total:
        print(f"kernel_blocks: {a.callgrind_out}: no instructions counted in {a.function}", file=sys.stderr)
        return 2
    print(f"{a.function}: {total:,} instructions executed (self), object {obj or 'unknown'}")
    for first, last, n, times, executed in sorted(basic_blocks(counts), key=lambda b: -b[4])[: a.top]:
        print(f"{first:#x}-{last:#x}  {n:4d} instructions x {times:>9,} = {executed:>12,}  {100 * executed / total:5.1f} %")
        if a.disasm:
            if not obj or not shutil.which("objdump"):
                print("  (no disassembly: objdump or the object file is missing)")
            else:
                print("\n".join("    " + l.strip() for l in disassembly(obj, first, last).splitlines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
