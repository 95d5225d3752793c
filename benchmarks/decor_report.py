"""Several spatial rounds and the adaptive walk scale: the table of docs/covariance.md
("Several spatial rounds and the adaptive walk").

For each configuration, ``clrestir covariance SCENE --mutations 0,1`` (16 seeds, 8
frames, 96x96, reference 1024 spp, pixel centres) in the aggressive regime of issue 16 (constant MIS,
history cap 100, 8 neighbours in r = 6 px, on-read mutation) or with the default
knobs, with ``--spatial-rounds`` 1 or 2 and the fixed or the adaptive walk scale; a run
whose ``covariance.csv`` already exists in OUT is reused. Prints one Markdown row per
configuration: near-neighbour correlation at k = 0 and k = 1, their ratio with the
paired jackknife error (``corr_near_delta_se / corr_near(k=0)``), the relative change
k=1 vs k=0 of variance, MSE, blurred MSE and OIDN MSE, and k = 1's acceptance rate.

    python benchmarks/decor_report.py --out out/decor      # ~3-6 min per run on 2 shared cores
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

AGGRESSIVE = ["--mis", "constant", "--temporal-cap", "100", "--spatial-neighbors", "8", "--spatial-radius", "6",
              "--mutation-placement", "on-read"]
ADAPTIVE = ["--mutation-step-mode", "adaptive", "--mutation-step", "0.5"]
IP9 = ["--mutation-independent-prob", "0.9"]
#: (regime, spatial rounds, proposal, tag of the run folder, extra options)
CONFIGS = [
    ("aggressive", 1, "fixed", "fixed", []),
    ("aggressive", 2, "fixed", "fixed", []),
    ("aggressive", 1, "adaptive", "adaptive", ADAPTIVE),
    ("aggressive", 2, "adaptive", "adaptive", ADAPTIVE),
    ("default", 1, "fixed", "fixed", []),
    ("default", 1, "adaptive", "adaptive", ADAPTIVE),
    ("default", 2, "fixed", "fixed", []),
    ("default", 2, "adaptive", "adaptive", ADAPTIVE),
    ("aggressive", 1, "fixed, indep. 0.9", "fixed-ip09", IP9),
    ("aggressive", 2, "fixed, indep. 0.9", "fixed-ip09", IP9),
    ("aggressive", 1, "adaptive, indep. 0.9", "adaptive-ip09", ADAPTIVE + IP9),
    ("default", 1, "adaptive, indep. 0.9", "adaptive-ip09", ADAPTIVE + IP9),
]


def run_dir(out: Path, scene: str, regime: str, rounds: int, tag: str) -> Path:
    return out / f"{scene}-{regime[:3]}-r{rounds}-{tag}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/decor")
    ap.add_argument("--scene", default="cornell-box")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--resolution", default="96x96")
    ap.add_argument("--pixel-filter", default="centre",
                    help="centre (default here, as in the on-read table: with the box filter the MSE columns are "
                         "dominated by the emitter's edge pixels, whose coverage noise no reuse touches) | box")
    ap.add_argument("--only", default=None, help="comma-separated indices into CONFIGS to run")
    ap.add_argument("--no-run", action="store_true", help="only tabulate the runs already in OUT")
    a = ap.parse_args()
    out = Path(a.out)
    only = None if a.only is None else {int(i) for i in a.only.split(",")}
    lines = ["| regime | rounds | walk scale | corr k=0 | corr k=1 | k=1/k=0 ± (paired) | variance | MSE | "
             "blur MSE | OIDN MSE | shared k=1 | accept |", "|" + "---|" * 12]
    for i, (regime, rounds, proposal, tag, extra) in enumerate(CONFIGS):
        d = run_dir(out, a.scene, regime, rounds, tag)
        if not (d / "covariance.csv").is_file():
            if a.no_run or (only is not None and i not in only):
                continue
            cmd = [sys.executable, "-m", "clrestir.cli.main", "covariance", a.scene, "--mutations", "0,1",
                   "--seeds", str(a.seeds), "--frames", str(a.frames), "--resolution", a.resolution,
                   "--reference-spp", "1024", "--spatial-rounds", str(rounds), "--pixel-filter", a.pixel_filter,
                   "-o", str(d), *extra]
            if regime == "aggressive":
                cmd += AGGRESSIVE
            subprocess.run(cmd, check=True)
        with open(d / "covariance.csv") as f:
            r0, r1 = [{k: (float(v) if v not in ("", None) and k not in ("scene", "mis") else v)
                       for k, v in row.items()} for row in csv.DictReader(f)]

        def rel(key):
            return f"{100 * (r1[key] / r0[key] - 1):+.1f} %"

        ratio = r1["corr_near"] / r0["corr_near"]
        ratio_se = r1["corr_near_delta_se"] / r0["corr_near"]
        acc = r1.get("acceptance_rate")
        lines.append(
            f"| {regime} | {rounds} | {proposal} | {r0['corr_near']:.3f} | {r1['corr_near']:.3f} | "
            f"{ratio:.3f} ± {ratio_se:.3f} | {rel('mean_variance')} | {rel('mse')} | {rel('blur_mse')} | "
            f"{rel('denoise_mse')} | {r1['shared_fraction']:.3f} | "
            f"{acc if isinstance(acc, str) else f'{acc:.3f}'} |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
