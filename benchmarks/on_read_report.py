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

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import covariance_table  # noqa: E402

AGGRESSIVE = ["--mis", "constant", "--temporal-cap", "100", "--spatial-neighbors", "8", "--spatial-radius", "6"]
PLACEMENTS = ("after-temporal", "on-read", "on-read-receiver", "on-read-all")
#: (regime, placement, independence probability or None for the default); the default
#: regime at 0.9 has no on-read-receiver row in docs/covariance.md's table
CONFIGS = [(regime, placement, ip) for regime in ("aggressive", "default") for ip in (None, 0.9)
           for placement in PLACEMENTS if (regime, placement, ip) != ("default", "on-read-receiver", 0.9)]


def run_dir(out: Path, regime: str, placement: str, ip) -> Path:
    tag = "agg" if regime == "aggressive" else "def"
    return out / (f"m-{tag}-{placement}" + (f"-ip{ip:g}".replace(".", "") if ip is not None else ""))


def main():
    ap = covariance_table.arguments(__doc__, "out/on-read")
    ap.add_argument("--pixel-filter", default=None, help="box | centre (docs/covariance.md's table: centre)")
    a = ap.parse_args()
    out = Path(a.out)
    lines = covariance_table.header(["regime", "placement", "indep. prob"])
    for regime, placement, ip in CONFIGS:
        d = run_dir(out, regime, placement, ip)
        if not (d / "covariance.csv").is_file():
            if a.no_run:
                continue
            opts = ["--mutation-placement", placement, *(AGGRESSIVE if regime == "aggressive" else [])]
            if ip is not None:
                opts += ["--mutation-independent-prob", str(ip)]
            if a.pixel_filter:
                opts += ["--pixel-filter", a.pixel_filter]
            covariance_table.run(d, a.scene, a.seeds, a.frames, a.resolution, opts)
        r0, r1 = covariance_table.read_pair(d)
        lines.append(covariance_table.row([regime, placement, ip if ip is not None else "default"], r0, r1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
