"""What the covariance reports (on_read_report.py, decor_report.py) share: one
``clrestir covariance SCENE --mutations 0,1`` run per configuration, reused when its
``covariance.csv`` exists, and one Markdown row per run comparing k = 1 with k = 0.

Row cells after a report's own columns: near-neighbour correlation at k = 0 and k = 1,
their ratio with the paired jackknife error (``corr_near_delta_se / corr_near(k=0)``),
the relative change k=1 vs k=0 of variance, MSE, blurred MSE and OIDN MSE, the shared
fraction and the acceptance rate at k = 1.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

COLUMNS = ["corr k=0", "corr k=1", "k=1/k=0 ± (paired)", "variance", "MSE", "blur MSE", "OIDN MSE", "shared k=1",
           "accept"]


def arguments(doc: str, out: str) -> argparse.ArgumentParser:
    """The options every report takes (its folder of runs OUT, default ``out``); a
    report adds its own."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=out)
    ap.add_argument("--scene", default="cornell-box")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--resolution", default="96x96")
    ap.add_argument("--no-run", action="store_true", help="only tabulate the runs already in OUT")
    return ap


def header(first: list[str]) -> list[str]:
    """The table's two header lines, the report's own columns ``first`` leading."""
    cols = [*first, *COLUMNS]
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def run(d: Path, scene: str, seeds: int, frames: int, resolution: str, options: list[str]) -> None:
    """``clrestir covariance`` with k = 0 and 1 and a 1024-spp reference into ``d``."""
    subprocess.run([sys.executable, "-m", "clrestir.cli.main", "covariance", scene, "--mutations", "0,1",
                    "--seeds", str(seeds), "--frames", str(frames), "--resolution", resolution,
                    "--reference-spp", "1024", *options, "-o", str(d)], check=True)


def read_pair(d: Path) -> tuple[dict, dict]:
    """The k = 0 and k = 1 rows of ``d/covariance.csv``, numbers as floats."""
    with open(d / "covariance.csv") as f:
        r0, r1 = [{k: (float(v) if v not in ("", None) and k not in ("scene", "mis") else v) for k, v in row.items()}
                  for row in csv.DictReader(f)]
    return r0, r1


def row(first: list, r0: dict, r1: dict) -> str:
    """One Markdown row: the report's own cells ``first``, then COLUMNS of the pair."""

    def rel(key):
        return f"{100 * (r1[key] / r0[key] - 1):+.1f} %"

    ratio = r1["corr_near"] / r0["corr_near"]
    ratio_se = r1["corr_near_delta_se"] / r0["corr_near"]
    acc = r1.get("acceptance_rate")
    cells = [*map(str, first), f"{r0['corr_near']:.3f}", f"{r1['corr_near']:.3f}", f"{ratio:.3f} ± {ratio_se:.3f}",
             rel("mean_variance"), rel("mse"), rel("blur_mse"), rel("denoise_mse"), f"{r1['shared_fraction']:.3f}",
             acc if isinstance(acc, str) else f"{acc:.3f}"]
    return "| " + " | ".join(cells) + " |"
