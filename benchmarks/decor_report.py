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

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import covariance_table  # noqa: E402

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
    ap = covariance_table.arguments(__doc__, "out/decor")
    ap.add_argument("--pixel-filter", default="centre",
                    help="centre (default here, as in the on-read table: with the box filter the MSE columns are "
                         "dominated by the emitter's edge pixels, whose coverage noise no reuse touches) | box")
    ap.add_argument("--only", default=None, help="comma-separated indices into CONFIGS to run")
    a = ap.parse_args()
    out = Path(a.out)
    only = None if a.only is None else {int(i) for i in a.only.split(",")}
    lines = covariance_table.header(["regime", "rounds", "walk scale"])
    for i, (regime, rounds, proposal, tag, extra) in enumerate(CONFIGS):
        d = run_dir(out, a.scene, regime, rounds, tag)
        if not (d / "covariance.csv").is_file():
            if a.no_run or (only is not None and i not in only):
                continue
            covariance_table.run(d, a.scene, a.seeds, a.frames, a.resolution,
                                 ["--spatial-rounds", str(rounds), "--pixel-filter", a.pixel_filter, *extra,
                                  *(AGGRESSIVE if regime == "aggressive" else [])])
        r0, r1 = covariance_table.read_pair(d)
        lines.append(covariance_table.row([regime, rounds, proposal], r0, r1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
