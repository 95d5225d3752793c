"""On-read mutation vs the other placements: the table of docs/covariance.md.

For each configuration, ``clrestir covariance cornell-box --mutations 0,1`` (16 seeds,
8 frames, 96x96, reference 1024 spp) in the aggressive regime of issue 16 (constant
MIS, history cap 100, 8 neighbours in r = 6 px) and with the default knobs; a run
whose ``covariance.csv`` already exists in OUT is reused. Prints one Markdown row per
configuration: near-neighbour correlation at k = 0 and k = 1, their ratio with the
paired jackknife error (``corr_near_delta_se / corr_near(k=0)``), and the relative
change k=1 vs k=0 of variance, MSE, blurred MSE and OIDN MSE.

    python benchmarks/on_read_report.py --out out/on-read     # ~2.5 min per run on 2 cores
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

AGGRESSIVE = ["--mis", "constant", "--temporal-cap", "100", "--spatial-neighbors", "8", "--spatial-radius", "6"]
CONFIGS = [  # (regime, placement, independence probability or None for the default)
    ("aggressive", "after-temporal", None),
    ("aggressive", "on-read", None),
    ("aggressive", "on-read-receiver", None),
    ("aggressive", "on-read-all", None),
    ("aggressive", "after-temporal", 0.9),
    ("aggressive", "on-read", 0.9),
    ("aggressive", "on-read-receiver", 0.9),
    ("aggressive", "on-read-all", 0.9),
    ("default", "after-temporal", None),
    ("default", "on-read", None),
    ("default", "on-read-receiver", None),
    ("default", "on-read-all", None),
    ("default", "after-temporal", 0.9),
    ("default", "on-read", 0.9),
    ("default", "on-read-all", 0.9),
]


def run_dir(out: Path, regime: str, placement: str, ip) -> Path:
    tag = "agg" if regime == "aggressive" else "def"
    return out / (f"m-{tag}-{placement}" + (f"-ip{ip:g}".replace(".", "") if ip is not None else ""))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/on-read")
    ap.add_argument("--scene", default="cornell-box")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--resolution", default="96x96")
    ap.add_argument("--no-run", action="store_true", help="only tabulate the runs already in OUT")
    ap.add_argument("--pixel-filter", default=None, help="box | centre (docs/covariance.md's table: centre)")
    a = ap.parse_args()
    out = Path(a.out)
    lines = ["| regime | placement | indep. prob | corr k=0 | corr k=1 | k=1/k=0 ± (paired) | variance | MSE | "
             "blur MSE | OIDN MSE | shared k=1 | accept |", "|" + "---|" * 12]
    for regime, placement, ip in CONFIGS:
        d = run_dir(out, regime, placement, ip)
        if not (d / "covariance.csv").is_file():
            if a.no_run:
                continue
            cmd = [sys.executable, "-m", "clrestir.cli.main", "covariance", a.scene, "--mutations", "0,1",
                   "--seeds", str(a.seeds), "--frames", str(a.frames), "--resolution", a.resolution,
                   "--reference-spp", "1024", "--mutation-placement", placement, "-o", str(d)]
            if regime == "aggressive":
                cmd += AGGRESSIVE
            if ip is not None:
                cmd += ["--mutation-independent-prob", str(ip)]
            if a.pixel_filter:
                cmd += ["--pixel-filter", a.pixel_filter]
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
            f"| {regime} | {placement} | {ip if ip is not None else 'default'} | {r0['corr_near']:.3f} | "
            f"{r1['corr_near']:.3f} | {ratio:.3f} ± {ratio_se:.3f} | {rel('mean_variance')} | {rel('mse')} | "
            f"{rel('blur_mse')} | {rel('denoise_mse')} | {r1['shared_fraction']:.3f} | "
            f"{acc if isinstance(acc, str) else f'{acc:.3f}'} |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
