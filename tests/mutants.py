"""Mutation testing of the fast suite: does some test fail for each plausible bug?

    python tests/mutants.py [--list] [--only NAME ...] [--quick] [--jobs N] [--timeout S]

Each mutant is one exact text replacement (file, old text, new text) in the kernels or
the host code, a bug somebody could plausibly write. It is applied to a scratch copy
of the tree (a temporary folder: never the tree you run this from), and pytest runs
against that copy with -x: first the tests listed for the mutant (the ones most
likely to catch it), then, unless --quick, the rest of the fast suite. The table
says whether it was caught, by which test, and how long that took. A mutant whose
old text is not found exactly once is reported as "does not apply" (the code moved
on; update the catalogue), never skipped silently. Not collected by pytest (no
test_ prefix).

The scratch copy imports its own clrestir: the copy's package folders are linked
into clrestir/ as the package_dir mapping of setup.cfg does, PYTHONPATH points at
the copy, and the harness checks that clrestir.program.KERNEL_DIR lies inside it
before it trusts any result.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DESELECT = ["--deselect", "tests/host/test_sweep.py::test_bench_vs_mitsuba_agrees_with_reference_on_diffuse_cornell"]
# test_sweep.py is left out of the full-suite runs unless --with-sweep: on 2026-12-17 it
# failed unmutated (a machine-tuned threshold and Mitsuba's JIT, issue 14), and with -x
# a failure there would be reported as catching every mutant.
SKIP_SWEEP = ["--ignore", "tests/host/test_sweep.py"]
IGNORE = shutil.ignore_patterns(".venv", ".git", "__pycache__", "*.egg-info", ".pytest_cache", "out", "*.exr", "*.png")


@dataclass
class Mutant:
    name: str
    file: str
    old: str
    new: str
    desc: str
    tests: list = field(default_factory=list)


M = Mutant
ORACLE = "tests/scene/test_oracles.py"
CONF = "tests/di/test_gris_confidence.py"
UNB = "tests/di/test_restir_unbiased.py"
MUT = "tests/di/test_mutation.py"
PT_SHIFT = "tests/pt/test_restir_pt_shift.py"
PT_REUSE = "tests/pt/test_restir_pt_reuse.py"
PATH = "tests/pt/test_path_reference.py"
CATALOGUE = [
    # ---- BSDF (kernels/scene/bsdf.h)
    M("schlick-exp4", "kernels/scene/bsdf.h", "return m2 * m2 * m;", "return m2 * m2;",
      "Schlick's exponent 4 instead of 5", [ORACLE, "tests/scene/test_bsdf.py"]),
    M("ggx-pdf-x2", "kernels/scene/bsdf.h", "float pdf_spec = g1 * bsdf_ggx_d(h, a2) / (4.0f * lo.z);",
      "float pdf_spec = 2.0f * g1 * bsdf_ggx_d(h, a2) / (4.0f * lo.z);", "GGX sampling pdf doubled",
      [ORACLE, "tests/scene/test_bsdf.py"]),
    M("ggx-g1-not-g2", "kernels/scene/bsdf.h", "float g2 = 1.0f / (1.0f + bsdf_ggx_lambda(lo, a2) + bsdf_ggx_lambda(li, a2));",
      "float g2 = 1.0f / (1.0f + bsdf_ggx_lambda(lo, a2));", "G1(wo) in place of the height-correlated G2", [ORACLE]),
    M("ggx-d-no-pi", "kernels/scene/bsdf.h", "return a2 / (CLR_PI * t * t);", "return a2 / (t * t);",
      "GGX D without 1/pi", [ORACLE, "tests/scene/test_bsdf.py"]),
    M("spec-4cos-i", "kernels/scene/bsdf.h", "float3 spec = F * (bsdf_ggx_d(h, a2) * g2 / (4.0f * lo.z));",
      "float3 spec = F * (bsdf_ggx_d(h, a2) * g2 / (4.0f * li.z));", "f_spec cos: divides by cos_i instead of cos_o",
      [ORACLE]),
    M("diffuse-one-transmittance", "kernels/scene/bsdf.h", "((1.0f - m.metallic) * CLR_INV_PI * td_o * td_i * li.z)",
      "((1.0f - m.metallic) * CLR_INV_PI * td_o * li.z)", "diffuse layer weighted by one transmittance (not reciprocal)",
      [ORACLE]),
    M("f0-no-metallic", "kernels/scene/bsdf.h",
      "        float3 f0 = mix((float3)(CLR_DIELECTRIC_F0), m.base_color, m.metallic);\n        float3 F = ",
      "        float3 f0 = (float3)(CLR_DIELECTRIC_F0);\n        float3 F = ", "F0 ignores metallic in f_r", [ORACLE]),
    M("lambert-no-inv-pi", "kernels/scene/bsdf.h", "return m.base_color * (CLR_INV_PI * li.z);",
      "return m.base_color * li.z;", "Lambert without 1/pi", [ORACLE, "tests/scene/test_bsdf.py"]),
    M("cosine-pdf-x2", "kernels/scene/bsdf.h", "float pdf_diff = li.z * CLR_INV_PI;", "float pdf_diff = 2.0f * li.z * CLR_INV_PI;",
      "cosine-sampling pdf doubled", [ORACLE, "tests/scene/test_bsdf.py"]),
    # ---- lights (kernels/scene/lights.h)
    M("light-pdf-no-pmf", "kernels/scene/lights.h", "lp.pdf = pmf / L.area;", "lp.pdf = 1.0f / L.area;",
      "triangle pdf without the pmf", [ORACLE, UNB]),
    M("light-pdf-no-area", "kernels/scene/lights.h", "lp.pdf = pmf / L.area;", "lp.pdf = pmf;",
      "triangle pdf without 1/area", [ORACLE, UNB]),
    M("spot-linear-falloff", "kernels/scene/lights.h", "return lp.emission * (t * t);", "return lp.emission * t;",
      "spot falloff t instead of t^2", [ORACLE]),
    M("solid-angle-no-d2", "kernels/scene/lights.h", "return lp.pdf * d2 / fmax(fabs(c), CLR_MIN_COS);",
      "return lp.pdf / fmax(fabs(c), CLR_MIN_COS);", "solid-angle light pdf without d^2", [ORACLE]),
    M("warp-linear", "kernels/scene/lights.h", "    float s = sqrt(u);\n    float b1 = v * s;", "    float s = u;\n    float b1 = v * s;",
      "triangle warp without the square root (not uniform)", [ORACLE, "tests/scene/test_lights.py"]),
    M("one-sided-emits-back", "kernels/scene/lights.h",
      "if ((lp.flags & CLR_LIGHT_DOUBLE_SIDED) ? c != 0.0f : c > 0.0f)", "if (c != 0.0f)",
      "one-sided emitters emit from the back", [ORACLE, "tests/scene/test_lights.py"]),
    # ---- target (kernels/restir/di/target.h)
    M("light-cos-dropped", "kernels/restir/di/target.h", "float g = (lp.delta ? 1.0f : fabs(dot(lp.normal, wi))) / d2;",
      "float g = 1.0f / d2;", "the cosine at the light dropped from the integrand", [ORACLE]),
    M("target-no-d2", "kernels/restir/di/target.h", "float g = (lp.delta ? 1.0f : fabs(dot(lp.normal, wi))) / d2;",
      "float g = (lp.delta ? 1.0f : fabs(dot(lp.normal, wi)));", "inverse-square falloff dropped", [ORACLE]),
    M("bsdf-area-no-cos", "kernels/restir/di/target.h", "return shading_bsdf_pdf(sp, wi) * fabs(dot(lp.normal, wi)) / d2;",
      "return shading_bsdf_pdf(sp, wi) / d2;", "BSDF pdf to area without the light cosine", [ORACLE, UNB]),
    M("target-no-ng-test", "kernels/restir/di/target.h", "dot(wi, sp.ng) > 0.0f && li.z > 0.0f", "li.z > 0.0f",
      "light from below the geometric surface leaks through shading normals", [ORACLE]),
    # ---- initial candidates (kernels/passes/di/initial.cl)
    M("initial-no-1-over-m", "kernels/passes/di/initial.cl",
      "        float w = p_mix > 0.0f ? t / (m * p_mix) : 0.0f;\n        if (cv",
      "        float w = p_mix > 0.0f ? t / p_mix : 0.0f;\n        if (cv",
      "RIS weight without 1/M (scalar loop with candidate visibility)",
      ["tests/di/test_candidate_visibility.py", UNB]),
    # the vector lanes (initial_light_lanes), the light candidates of triangle-light
    # Lambert scenes with the power sampler: most of the suite's renders
    M("initial-lanes-no-1-over-m", "kernels/passes/di/initial.cl",
      "        float w = p_mix > 0.0f ? t / (m * p_mix) : 0.0f;\n        cw[j]",
      "        float w = p_mix > 0.0f ? t / p_mix : 0.0f;\n        cw[j]", "lanes: RIS weight without 1/M",
      [UNB, "tests/host/test_pipeline.py"]),
    M("initial-lanes-no-bsdf-mixture", "kernels/passes/di/initial.cl",
      "float p_mix = (nlf * lpdf + nbf * pa) / m;", "float p_mix = (nlf * lpdf) / m;",
      "lanes: light candidates ignore the BSDF half of the mixture", [UNB, "tests/di/test_paths.py"]),
    M("initial-lanes-stale-draw", "kernels/passes/di/initial.cl", "rng->key.w += n; /* the n draws",
      "rng->key.w += n - 1u; /* the n draws", "lanes: the BSDF candidate re-uses the last light candidate's draw",
      ["tests/di/test_initial_lanes.py", UNB]),
    M("initial-no-bsdf-mixture", "kernels/passes/di/initial.cl",
      "        float p_mix = ((float)nl * lp.pdf + (float)nb * bsdf_pdf_area(sp, lp)) / m;\n        float w = p_mix > 0.0f ? t",
      "        float p_mix = ((float)nl * lp.pdf) / m;\n        float w = p_mix > 0.0f ? t",
      "light candidates ignore the BSDF half of the mixture", [UNB, "tests/di/test_paths.py"]),
    M("initial-confidence-0", "kernels/passes/di/initial.cl", "    r.confidence = 1.0f;\n", "    r.confidence = 0.5f;\n",
      "initial confidence 0.5 instead of 1", [UNB, CONF]),
    # ---- reservoir (kernels/restir/di/reservoir.h)
    M("stream-pick-inverted", "kernels/restir/di/reservoir.h", "if (rnd * r->weight_sum < w) {", "if (rnd * r->weight_sum > w) {",
      "reservoir keeps a candidate with probability 1 - w/sum", ["tests/di/test_ris.py", UNB]),
    M("finalize-no-target", "kernels/restir/di/reservoir.h", "? r->weight_sum / r->target : 0.0f;", "? r->weight_sum : 0.0f;",
      "W = sum(w) without 1/p-hat(Y)", ["tests/di/test_ris.py", UNB]),
    # ---- GRIS (kernels/restir/di/gris.h)
    M("pairwise-no-k-split", "kernels/restir/mis.h", "return mis_ratio(ci * pi_xi, ci * pi_xi + (c0 / k) * p0_xi) / k;",
      "return mis_ratio(ci * pi_xi, ci * pi_xi + c0 * p0_xi) / k;", "pairwise reused weight: c0 not split k ways",
      [CONF, UNB]),
    M("pairwise-no-confidence", "kernels/restir/mis.h", "return mis_ratio(ci * pi_xi, ci * pi_xi + (c0 / k) * p0_xi) / k;",
      "return mis_ratio(pi_xi, pi_xi + p0_xi / k) / k;", "confidence dropped from the pairwise reused weight",
      [CONF, UNB]),
    M("balance-canonical-no-c0", "kernels/restir/di/gris.h", "m0 = mis_ratio(c0 * p0_x0, c0 * p0_x0 + m0_acc);",
      "m0 = mis_ratio(p0_x0, p0_x0 + m0_acc);", "balance canonical weight without c0", [CONF, UNB]),
    M("defensive-canonical-share", "kernels/restir/mis.h", "return canonical ? (1.0f + k * m_pairwise) / (k + 1.0f)",
      "return canonical ? (1.0f + m_pairwise) / (k + 1.0f)", "defensive pairwise: canonical term not scaled by k",
      [CONF, UNB]),
    M("constant-no-normalise", "kernels/restir/di/gris.h",
      "out.weight_sum = csum > 0.0f ? out.weight_sum / csum : 0.0f;", "out.weight_sum = out.weight_sum;",
      "constant MIS without 1/sum(c)", [CONF, UNB]),
    M("gris-reused-own-target", "kernels/restir/di/gris.h", "reservoir_stream(&out, m * p0_xi * ri.ucw,",
      "reservoir_stream(&out, m * pi_xi * ri.ucw,", "reused input weighted by its own pixel's target, not the receiver's",
      [CONF, UNB]),
    M("confidence-not-summed", "kernels/restir/di/gris.h", "    out.confidence = csum;\n", "    out.confidence = c0;\n",
      "combined confidence is the canonical's only", [CONF, UNB]),
    M("cap-ignored-in-input", "kernels/restir/di/gris.h", "r.confidence = fmin(r.confidence, cap);", "r.confidence = r.confidence;",
      "confidence cap never applied to reused inputs", [CONF]),
    # ---- temporal (kernels/passes/di/temporal.cl)
    M("temporal-cap-skipped", "kernels/passes/di/temporal.cl", "temporal->cap * cur.confidence, temporal->mis",
      "INFINITY, temporal->mis", "temporal confidence cap skipped", [CONF, UNB]),
    M("temporal-current-eye", "kernels/passes/di/temporal.cl", "float3 prev_eye = params->prev_cam_origin.xyz;",
      "float3 prev_eye = params->cam_origin.xyz;", "temporal input's target from the current camera", [CONF]),
    M("temporal-surface-mismatch", "kernels/passes/di/temporal.cl", "prev_surfaces, prev_reservoirs, &prev_pixel, &prev_item",
      "prev_surfaces, prev_reservoirs, &pixel, &prev_item", "history's target on the previous surface at the current pixel",
      [UNB, CONF]),
    # ---- spatial (kernels/passes/di/spatial.cl)
    M("spatial-neighbour-own-surface", "kernels/passes/di/spatial.cl", "        nsurf[n] = q;\n", "        nsurf[n] = pixel;\n",
      "neighbour's target evaluated on the receiving pixel's surface", [CONF, UNB]),
    # ---- mutations (kernels/restir/di/mutation.h)
    M("mutation-w-inverted", "kernels/restir/di/mutation.h", ": w * (tx / ty);", ": w * (ty / tx);",
      "the mutation's W update inverted", [MUT]),
    M("independence-hastings-inverted", "kernels/restir/di/mutation.h", ": (ty * x.pdf) / (tx * y.pdf);",
      ": (ty * y.pdf) / (tx * x.pdf);", "independence move's Hastings ratio inverted", [MUT]),
    M("hop-no-area-jacobian", "kernels/restir/di/mutation.h", ": (ty * aj) / (tx * ai);", ": ty / tx;",
      "triangle hop without the area Jacobian", [MUT]),
    M("mutation-accept-inverted", "kernels/restir/di/mutation.h", "if (!(c.y < ratio))", "if (!(c.y > ratio))",
      "accept with probability 1 - min(1, ratio)", [MUT]),
    M("exp-step-one-sided", "kernels/restir/di/mutation.h", "d.x = step * exp(-l * t0) * (q.x < 0.5f ? -1.0f : 1.0f);",
      "d.x = step * exp(-l * t0);", "exponential step kernel always steps right in u (not symmetric)", [MUT]),
    M("mutation-rng-shared", "kernels/passes/di/mutate.cl", "CLR_PASS_MUTATION, sample);", "CLR_PASS_INITIAL, sample);",
      "mutation RNG stream collides with the initial pass's", ["tests/di/test_mutation_streams.py", MUT]),
    # ---- RNG (kernels/common/rng.h)
    M("rng-sub-ignored", "kernels/common/rng.h", "return rng_init(seed, pixel, frame, pass | (sub << 4));",
      "return rng_init(seed, pixel, frame, pass);", "the sample index does not change the stream (R samples correlated)",
      ["tests/common/test_rng.py", "tests/di/test_duplicates.py", UNB]),
    M("rng-next-not-advanced", "kernels/common/rng.h", "inline float rng_next(Rng* r)\n{\n    r->key.w += 1u;",
      "inline float rng_next(Rng* r)\n{\n    r->key.w += 0u;", "rng_next returns the same number every call",
      ["tests/common/test_rng.py", "tests/di/test_ris.py"]),
    # ---- shading and reference
    M("shade-no-spp-average", "kernels/passes/di/shade.cl", "L += sum / (float)params->samples_per_pixel;", "L += sum;",
      "R reservoir samples summed, not averaged", ["tests/di/test_paths.py", UNB]),
    M("reference-balance-dropped", "kernels/passes/reference.cl", "float den = lp.pdf + bsdf_pdf_area(sp, lp);",
      "float den = lp.pdf;", "reference light strategy without the MIS denominator", [UNB]),
    M("gbuffer-no-half-pixel", "kernels/passes/gbuffer.cl",
      "float cx = (float)(pixel % w) + 0.5f, cy = (float)(pixel / w) + 0.5f; /* pixel centre */",
      "float cx = (float)(pixel % w), cy = (float)(pixel / w); /* pixel centre */",
      "primary rays and motion vectors from pixel corners instead of centres",
      ["tests/host/test_pipeline.py", UNB]),
    # ---- ReSTIR PT (kernels/restir/pt/) and the path reference (kernels/passes/path/)
    M("pt-jacobian-inverted", "kernels/restir/pt/shift.h", "float j = (pdf_y * geo_y) / (pdf_x * geo_x);",
      "float j = (pdf_x * geo_x) / (pdf_y * geo_y);", "reconnection Jacobian inverted",
      [PT_SHIFT, PT_REUSE]),
    M("pt-weight-no-jacobian", "kernels/restir/pt/reuse.h", "float w = m * pc_y * ri.ucw * t.jacobian;",
      "float w = m * pc_y * ri.ucw;", "shifted input's resampling weight without |J|", [PT_REUSE]),
    M("pt-canonical-not-split", "kernels/restir/pt/reuse.h", "float m0 = (k == 0) ? 1.0f : (const_mis ? c0 : m0_acc / kf);",
      "float m0 = (k == 0) ? 1.0f : (const_mis ? c0 : m0_acc);", "pairwise canonical weight not divided by k",
      [PT_REUSE]),
    M("path-nee-no-mis", "kernels/passes/path/reference.cl",
      "float den = lp.pdf + (no_mis ? 0.0f : bsdf_pdf_area(sp, lp));", "float den = lp.pdf;",
      "path reference: NEE weighted 1 beside the MIS-weighted BSDF hit (direct light counted 1.x times)", [PATH]),
    M("path-throughput-no-pdf", "kernels/passes/path/reference.cl", "beta *= shading_bsdf_cos(sp, wi) / pdf_w;",
      "beta *= shading_bsdf_cos(sp, wi);", "path reference: bounce throughput without 1/pdf", [PATH]),
]

# Bugs that do not bias any estimate, so no unbiasedness test can catch them; listed
# here (--list) instead of in the catalogue, with the reason.
EQUIVALENT = [
    ("temporal-motion-sign", "kernels/restir/neighbors.h history_pixel: motion vector followed backwards. The history then comes "
     "from another pixel, but GRIS evaluates its MIS weights on the surface it came from, so the estimate stays "
     "unbiased (only less history is reused)."),
    ("spatial-self-neighbour", "kernels/passes/di/spatial.cl: the pixel itself accepted as a neighbour. GRIS is "
     "unbiased for dependent inputs (linearity of expectation over the inputs), so a copy of the canonical input "
     "changes the variance, not the mean."),
]


# --------------------------------------------------------------------------------------
def _scratch(root: Path) -> tuple[Path, Path]:
    """Copy of the tree in a fresh temporary folder, with ../shared linked beside it
    (tests/conftest.py looks for the third-party scenes there)."""
    tmp = Path(tempfile.mkdtemp(prefix="clrestir-mutant-"))
    tree = tmp / "tree"
    shutil.copytree(root, tree, ignore=IGNORE, symlinks=True)
    shared = root.parent / "shared"
    if shared.is_dir():
        (tmp / "shared").symlink_to(shared)
    # setup.cfg maps these top-level folders into the package: mirror that here, so
    # the copy imports its own kernels and never the editable install's
    for sub, src in (("kernels", "kernels"), ("cli", "cli"), ("scenes", "scenes")):
        link = tree / "clrestir" / sub
        if not link.exists():
            link.symlink_to(Path("..") / src)
    return tmp, tree


def _env(tree: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree) + os.pathsep + str(tree / "tests")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _check_isolated(tree: Path) -> None:
    out = subprocess.run([sys.executable, "-c", "import clrestir.program as p; print(p.KERNEL_DIR.resolve())"],
                         cwd=tree, env=_env(tree), capture_output=True, text=True, check=True).stdout.strip()
    if not Path(out).is_relative_to(tree.resolve()):
        raise SystemExit(f"mutants.py: the scratch copy imports kernels from {out}, not from {tree}; refusing to run")


def _apply(tree: Path, m: Mutant) -> bool:
    path = tree / m.file
    if not path.is_file():
        return False
    text = path.read_text()
    if text.count(m.old) != 1:
        return False
    path.write_text(text.replace(m.old, m.new))
    return True


_FAIL = re.compile(r"^(FAILED|ERROR) (\S+)", re.M)


def _pytest(tree: Path, paths: list, timeout: float) -> tuple[str, str, float]:
    """('caught', test) / ('survived', '') / ('timeout', ''), seconds."""
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *DESELECT, *paths]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, env=_env(tree), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return "timeout", "", time.perf_counter() - t0
    dt = time.perf_counter() - t0
    if proc.returncode == 0:
        return "survived", "", dt
    hit = _FAIL.search(out)
    if hit:
        return "caught", hit.group(2).split(" - ")[0], dt
    if proc.returncode == 5:  # nothing collected
        return "survived", "", dt
    return "caught", f"pytest exit {proc.returncode} ({out.strip().splitlines()[-1][:60] if out.strip() else ''})", dt


def run_one(m: Mutant, quick: bool, timeout: float, with_sweep: bool = False) -> dict:
    tmp, tree = _scratch(ROOT)
    try:
        if not _apply(tree, m):
            return dict(name=m.name, status="does not apply", test="", seconds=0.0)
        _check_isolated(tree)
        first = [t for t in m.tests if (tree / t).is_file()]
        status, test, dt = _pytest(tree, first, timeout) if first else ("survived", "", 0.0)
        if status == "survived" and not quick:
            status, test, dt2 = _pytest(tree, first + ["tests"] + ([] if with_sweep else SKIP_SWEEP), timeout)
            dt += dt2
        return dict(name=m.name, status=status, test=test, seconds=dt)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="print the catalogue and exit")
    ap.add_argument("--only", action="append", metavar="NAME", help="run only this mutant (repeatable)")
    ap.add_argument("--quick", action="store_true", help="run only each mutant's listed tests")
    ap.add_argument("--jobs", type=int, default=1, help="mutants run at once (default 1)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per pytest run (default 900)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of the listed tests")
    ap.add_argument("--with-sweep", action="store_true", help="include tests/host/test_sweep.py in full-suite runs")
    a = ap.parse_args(argv)
    cat = CATALOGUE
    if a.list:
        for m in cat:
            print(f"{m.name:32s} {m.file:30s} {m.desc}")
        print("\nequivalent (not run):\n" + "\n".join(f"  {n}: {why}" for n, why in EQUIVALENT))
        return 0
    if a.only:
        unknown = set(a.only) - {m.name for m in cat}
        if unknown:
            print(f"mutants.py: unknown mutant(s): {', '.join(sorted(unknown))} (see --list)", file=sys.stderr)
            return 2
        cat = [m for m in cat if m.name in a.only]
    if not a.no_baseline:
        tmp, tree = _scratch(ROOT)
        try:
            _check_isolated(tree)
            tests = sorted({t for m in cat for t in m.tests})
            status, test, dt = _pytest(tree, tests, a.timeout)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        print(f"baseline (unmutated, {len(tests)} test files): {'FAILS at ' + test if status != 'survived' else 'passes'}"
              f" in {dt:.0f} s", flush=True)
        if status != "survived":
            return 1
    print(f"{'mutant':32s} {'result':15s} {'seconds':>8s}  caught by", flush=True)
    rows = []

    def one(m):
        r = run_one(m, a.quick, a.timeout, a.with_sweep)
        print(f"{r['name']:32s} {r['status']:15s} {r['seconds']:8.0f}  {r['test']}", flush=True)
        return r

    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        rows = list(ex.map(one, cat))
    applied = [r for r in rows if r["status"] != "does not apply"]
    caught = sum(r["status"] == "caught" for r in applied)
    print(f"\n{caught}/{len(applied)} applicable mutants caught"
          f"{' (--quick: listed tests only)' if a.quick else ''}; "
          f"{len(rows) - len(applied)} do not apply; {sum(r['status'] == 'timeout' for r in rows)} timed out")
    return 0 if caught == len(applied) else 1


if __name__ == "__main__":
    sys.exit(main())
