"""The README's frame-time table: `bench_frame.py`'s frame rows on every PoCL platform.

Runs ``bench_frame.py --no-startup --quality-spp 0 --pt-depths 3 --no-on-read --json``
``--runs`` times on each PoCL platform this machine has (Debian's ``pocl-opencl-icd``
and pip's wheel, chosen by ``PYOPENCL_CTX``), the platforms alternating within each run
so that a slow spell of this shared machine hits both, and prints the table: per row
(ReSTIR DI on cornell-box and cornell-many-lights, ReSTIR PT at depth 3 on cornell-box
and door-ajar, 512x512, default knobs), the frame's median ms and its stages, and frame /
Embree for the same counted rays (each run's median of its paired batches,
``bench_frame.paired_frames``), as the range over runs. ``--write`` replaces the table
between the PERFORMANCE-FRAMES markers in README.md (written whole, or not at all).

    python benchmarks/readme_performance.py --runs 2            # print the table
    python benchmarks/readme_performance.py --runs 3 --write    # and put it in README.md
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
README = HERE.parent / "README.md"
BEGIN = "<!-- PERFORMANCE-FRAMES:BEGIN (benchmarks/readme_performance.py) -->"
END = "<!-- PERFORMANCE-FRAMES:END -->"
SAVED = HERE.parent / "out" / "readme_performance.json"
STAGES = ("gbuffer", "initial", "temporal", "mutation", "spatial", "shade")
# issue 15 (ReSTIR PT at depth 3) and issue 18 (ReSTIR DI): frame <= 2.5x Embree's time for its rays
TARGET = "≤ 2.5×"


def pocl_platforms() -> list[tuple[int, str]]:
    """(index, version) of every PoCL platform, in PyOpenCL's order."""
    import pyopencl as cl

    from clrestir.device import is_pocl_platform

    return [(i, p.version) for i, p in enumerate(cl.get_platforms()) if is_pocl_platform(p)]


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def run_once(platform: int, frames: int) -> dict:
    """One bench_frame.py run on `platform`; its JSON document."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rows.json"
        env = dict(os.environ, PYOPENCL_CTX=f"{platform}:0")
        cmd = [sys.executable, str(HERE / "bench_frame.py"), "--no-startup", "--quality-spp", "0", "--pt-depths", "3",
               "--no-on-read", "--frames", str(frames), "--json", str(out)]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode != 0 or not out.exists():
            tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
            raise SystemExit(f"readme_performance: bench_frame.py on platform {platform} failed: {tail[0]}")
        return json.loads(out.read_text())


def _label(row: dict) -> str:
    kind = "ReSTIR DI" if row["integrator"] == "di" else f"ReSTIR PT, depth {row['depth']}"
    return f"{kind}, {row['scene']}"


def _span(values, fmt: str, unit: str = "") -> str:
    """The median over runs, and the range when there is one."""
    med, lo, hi = (format(v, fmt) for v in (statistics.median(values), min(values), max(values)))
    return f"{med}{unit}" if lo == hi else f"{med}{unit} ({lo}–{hi})"


def table(docs: dict[str, list[dict]]) -> list[str]:
    """Markdown rows: one per bench row and platform."""
    lines = ["| frame (512×512, default knobs) | PoCL | ms per frame | stages: gbuffer, initial, temporal, mutation, "
             "spatial, shade [ms] | frame / Embree | target |", "|---|---|---|---|---|---|"]
    first = next(iter(docs.values()))
    for j, row in enumerate(first[0]["rows"]):
        for n, runs in docs.items():
            rows = [d["rows"][j] for d in runs]
            stages = ", ".join(f"{statistics.median(r['stages'].get(k, 0.0) for r in rows):.0f}" for k in STAGES)
            ratios = [statistics.median(r["ratios"]) for r in rows if r["ratios"]]
            ratio = _span(ratios, ".2f", "×") if ratios else "no Embree"
            lines.append(f"| {_label(row)} | {n} | {_span([r['wall_ms'] for r in rows], '.0f')} | {stages} | "
                         f"{ratio} | {TARGET} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=2, help="bench_frame.py runs per platform (default 2)")
    ap.add_argument("--frames", type=int, default=8, help="timed frames per row and run (default 8)")
    ap.add_argument("--write", action="store_true", help="replace the table in README.md")
    ap.add_argument("--from", dest="source", metavar="JSON",
                    help="make the table from the runs a previous invocation saved (no new runs)")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.frames < 1:
        ap.error("--runs and --frames must be at least 1")
    text = README.read_text()
    if a.write and (text.count(BEGIN) != 1 or text.count(END) != 1):
        raise SystemExit(f"readme_performance: {README}: expected one {BEGIN} ... {END} block")
    if a.source:
        try:
            saved = json.loads(Path(a.source).read_text())
            docs, secs, a.runs = saved["docs"], saved["seconds"], saved["runs"]
            cpu, cores = saved["cpu"], saved["cores"]
        except (OSError, ValueError, KeyError) as err:
            raise SystemExit(f"readme_performance: {a.source}: not a saved run ({err})")
    else:
        plats = pocl_platforms()
        if not plats:
            raise SystemExit("readme_performance: no PoCL platform")
        t0 = time.perf_counter()
        docs = {}
        for _ in range(a.runs):
            for idx, _version in plats:
                d = run_once(idx, a.frames)
                name = d["platform"].split("PoCL")[-1].split()[0].rstrip(",")
                docs.setdefault(name, []).append(d)
        secs = time.perf_counter() - t0
        cpu, cores = cpu_name(), os.cpu_count()
        SAVED.parent.mkdir(parents=True, exist_ok=True)
        SAVED.write_text(json.dumps({"docs": docs, "seconds": secs, "runs": a.runs, "cpu": cpu, "cores": cores}))
        print(f"(runs saved in {SAVED}; --from {SAVED} remakes the table from them)", file=sys.stderr)
    any_doc = next(iter(docs.values()))[0]
    lines = [f"Generated by `python benchmarks/readme_performance.py --runs {a.runs}` in {secs:.0f} s on "
             f"{cpu} ({cores} cores; device {any_doc['device'].strip()}): medians over the runs "
             "(range in brackets), the platforms alternating within each run; stages are medians. frame / Embree "
             "is each run's median over four batches of frames, each batch against the Embree pass after it "
             "(`bench_frame.py`).", "", *table(docs)]
    block = "\n".join([BEGIN, *lines, END])
    print(block)
    if a.write:
        start, stop = text.index(BEGIN), text.index(END) + len(END)
        tmp = README.with_suffix(".md.tmp")
        tmp.write_text(text[:start] + block + text[stop:])
        os.replace(tmp, README)
    return 0


if __name__ == "__main__":
    sys.exit(main())
