#!/usr/bin/env bash
# The kernels under Oclgrind (an OpenCL 1.2 simulator that checks every memory access,
# API call and work-item interleaving): each integrator renders a tiny image with
# --check-api --data-races (invalid memory accesses are always checked), and the
# trace kernels run a few rays. Exit 1 on any reported error; 0 with a printed reason
# where oclgrind is not installed (Debian: apt-get install oclgrind).
#
# Run from an environment where `python -m clrestir.cli.main` works (the CI venv);
# PYTHON overrides the interpreter. The kernels need nothing from the caller: PyOpenCL
# defines PYOPENCL_USING_OCLGRIND there and kernels/common/builtins.h adapts to it.
#
# Not gating: --uninitialized. Oclgrind 21.10 (Debian 12) itself crashes (SIGSEGV in
# Uninitialized::instructionExecuted) on the shufflevector with undef lanes that clang
# 14 emits for vector widening such as (float8)(float4, float4); it is run, and a crash
# without a report is printed as such, while a report fails the script.
set -uo pipefail
cd "$(dirname "$0")/.."

if ! command -v oclgrind >/dev/null 2>&1; then
  echo "oclgrind: skipped: oclgrind is not installed (Debian: apt-get install oclgrind)"
  exit 0
fi
PY="${PYTHON:-python}"
if ! "$PY" -c "import clrestir" >/dev/null 2>&1; then
  echo "oclgrind: cannot import clrestir with $PY (activate the venv or set PYTHON)" >&2
  exit 1
fi

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
export XDG_CACHE_HOME="${XDG_CACHE_HOME:-$tmp/cache}"

# Reports of one run: every block of the --log file (kernel diagnostics: invalid
# accesses, data races, uninitialised values), and the API errors and fatal errors
# Oclgrind prints on stderr, less PyOpenCL's own probe of the NVIDIA-only device query
# 0x4000 (CL_DEVICE_COMPUTE_CAPABILITY_MAJOR_NV) at every build, which Oclgrind answers
# CL_INVALID_VALUE and PyOpenCL ignores (found with gdb on clGetDeviceInfo).
reports() {
  "$PY" - "$1" "$2" <<'EOF'
import re, sys
log, out = (open(f, errors="replace").read() for f in sys.argv[1:3])
probe = ("Oclgrind - OpenCL runtime error detected", "Function: clGetDeviceInfo",
         "Error:    CL_INVALID_VALUE", "For argument 'param_name'")
blocks = [b for b in re.split(r"\n\s*\n", log) if b.strip()]
blocks += [b for b in re.split(r"\n\s*\n", out) if b.strip().startswith(("Oclgrind - ", "OCLGRIND FATAL"))]
for block in blocks:
    if tuple(l.strip() for l in block.strip().splitlines()) != probe:
        print(block.strip() + "\n")
EOF
}

fail=0
# check NAME OCLGRIND_FLAGS -- COMMAND...
check() {
  local name="$1" flags="$2"
  shift 3
  local log="$tmp/$name.log" out="$tmp/$name.out"
  : >"$log"
  # shellcheck disable=SC2086
  oclgrind $flags --log "$log" "$@" >"$out" 2>&1
  local rc=$?
  local found
  found="$(reports "$log" "$out")"
  if [ -n "$found" ]; then
    echo "oclgrind: $name: errors reported:" >&2
    echo "$found" >&2
    fail=1
  elif [ "$rc" -ne 0 ]; then
    echo "oclgrind: $name: exit $rc:" >&2
    tail -n 20 "$out" >&2
    return "$rc"
  else
    echo "oclgrind: $name: clean"
  fi
  return 0
}

cli=("$PY" -m clrestir.cli.main)
gate="--check-api --data-races"

# Negative control: an out-of-bounds write and a race must be reported, or the checks
# below prove nothing.
: >"$tmp/control.log"
# shellcheck disable=SC2086
oclgrind $gate --log "$tmp/control.log" "$PY" - >"$tmp/control.out" 2>&1 <<'EOF'
import numpy as np, pyopencl as cl
ctx = cl.create_some_context(interactive=False)
q = cl.CommandQueue(ctx)
a = np.ones(4, np.float32)
b = cl.Buffer(ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=a)
src = "__kernel void k(__global float* a) { int i = get_global_id(0); a[i + 1] = a[i]; }"
cl.Program(ctx, src).build().k(q, (4,), None, b)
q.finish()
EOF
control="$(reports "$tmp/control.log" "$tmp/control.out")"
if ! grep -q "Invalid write" <<<"$control" || ! grep -q "data race" <<<"$control"; then
  echo "oclgrind: the negative control (out-of-bounds write, race) was not reported:" >&2
  cat "$tmp/control.out" "$tmp/control.log" >&2
  exit 1
fi
check restir "$gate" -- "${cli[@]}" render cornell-box --resolution 8x8 --frames 2 -o "$tmp/a.exr" || fail=1
check restir-glossy-mutations "$gate" -- "${cli[@]}" render cornell-box-glossy --resolution 8x8 --frames 2 \
  --mutations 2 --visibility-reuse --mutation-visibility -o "$tmp/b.exr" || fail=1
check restir-many-lights-pairwise "$gate" -- "${cli[@]}" render cornell-many-lights --resolution 8x8 --frames 2 \
  --mis pairwise --samples-per-pixel 2 --mutations 1 -o "$tmp/c.exr" || fail=1
check restir-light-bvh "$gate" -- "${cli[@]}" render cornell-many-lights --resolution 8x8 --frames 2 \
  --light-sampler bvh --mutations 1 --mutation-placement on-read -o "$tmp/e.exr" || fail=1
check restir-candidate-visibility "$gate" -- "${cli[@]}" render cornell-box-glossy --resolution 8x8 --frames 2 \
  --candidate-visibility --initial-bsdf-candidates 2 -o "$tmp/g.exr" || fail=1
check pt-on-read "$gate" -- "${cli[@]}" render cornell-box --integrator pt --resolution 8x8 --frames 2 \
  --max-depth 3 --mutation-placement on-read -o "$tmp/f.exr" || fail=1
check reference "$gate" -- "${cli[@]}" reference cornell-box-glossy --resolution 8x8 --spp 4 -o "$tmp/d.exr" || fail=1
check trace "$gate" -- "$PY" - <<'EOF' || fail=1
import numpy as np
try:
    from clrestir.accel import DeviceBvh, DeviceBvh8, build_bvh, collapse8, occluded as occ2, trace as tr2
    occ8, tr8 = occ2, tr2
except ImportError:  # trees before clrestir.accel
    from clrestir.bvh import DeviceBvh, build_bvh, occluded as occ2, trace as tr2
    from clrestir.bvh8 import DeviceBvh8, collapse8, occluded8 as occ8, trace8 as tr8
from clrestir.device import get_device
from clrestir.scene.generators import cornell_box
dev = get_device()
s = cornell_box()
tri = s.positions[s.indices].astype(np.float32)
v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
bvh = build_bvh(v0, v1, v2)
d2, d8 = DeviceBvh(dev, bvh, v0, v1, v2), DeviceBvh8(dev, collapse8(bvh), v0, v1, v2)
rng = np.random.default_rng(1)
o = np.tile(np.float32([[0.278, 0.273, -0.8]]), (16, 1))  # the camera: some rays leave the open front
d = (np.array([0, 0, 1.0]) + 0.3 * rng.standard_normal((16, 3))).astype(np.float32)
t2, t8 = tr2(dev, d2, o, d, np.inf), tr8(dev, d8, o, d, np.inf)
assert np.array_equal(t2[1], t8[1]) and (t8[1] >= 0).sum() >= 8
assert np.array_equal(occ2(dev, d2, o, d, 1.0), occ8(dev, d8, o, d, 1.0))
EOF

# Not gating (see the header): a report fails, a crash of the checker is printed.
ulog="$tmp/uninitialized.log"
# (in a subshell, so that its crash message lands in the file, not on the terminal)
(oclgrind --uninitialized --log "$ulog" "${cli[@]}" render cornell-box --resolution 8x8 --frames 1 \
  -o "$tmp/u.exr" >"$tmp/u.out" 2>&1; exit $?) 2>>"$tmp/u.out"
urc=$?
found="$(reports "$ulog" "$tmp/u.out")"
if [ -n "$found" ]; then
  echo "oclgrind: uninitialized: errors reported:" >&2
  echo "$found" >&2
  fail=1
elif [ "$urc" -eq 0 ]; then
  echo "oclgrind: uninitialized: clean"
else
  echo "oclgrind: uninitialized: not checked: oclgrind itself exited $urc with no report (Oclgrind 21.10's" \
    "uninitialized checker crashes on clang 14's shufflevector with undef lanes)"
fi
exit "$fail"
