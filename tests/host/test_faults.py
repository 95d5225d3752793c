"""Faults, injected (issue 23): a full disk, interrupts at any moment, kills.

What must hold after each fault: the command (or call) fails with one line naming the
file and the cause, exit != 0; the output folder holds only complete files (each opens
with its reader, has the expected size, and an EXR's pixels match the checksum
clrestir stores) and no temporary (no ``.NAME.*`` file).

How the faults are made:

- Full disk: a 200 KiB tmpfs mounted inside the test (root; skipped with the reason
  where mounting is not permitted), read-only tmpfs for EROFS; where no mount is
  possible, RLIMIT_FSIZE on a child (EFBIG from the C++ EXR writer itself, no root)
  and an ``open`` shim whose file objects fail with ENOSPC/EACCES/EIO/EDQUOT after N
  bytes (Pillow, matplotlib and text writes go through Python file objects).
- Interrupts: ``tests/host/fault_child.py`` writes EXR, PNG and text files in a loop while
  this module sends SIGINT and SIGTERM alternately at random delays (uniform 0-4 ms,
  fixed seed) until the child has taken 300 of them (400-1500 are sent: signals
  that arrive together coalesce). Why that is enough: the child counts the signals
  that arrived *inside* the critical windows (create / publish / remove the temporary,
  deferred by ``clrestir.atomic.deferred_signals``), and the test requires at least
  20 of them; on 17 Dec 2026 (2 busy cores) 300-1800 per run landed in a
  window (the fsync makes the publish step the longest part of a small write), the
  rest inside the writes. The same flood against the pre-issue-23 writer (the
  negative control) left 5-19 temporaries per run, so the check can fail.
- The CLI end to end: SIGINT, SIGTERM and kill -9 at random delays (fixed seed)
  during ``clrestir render --every-frame`` and ``clrestir sweep`` at 8x8-16x16; one of
  each in the fast run, 6 of each under ``-m slow``.
- kill -9 on the writer loop at 12 random delays (40 under ``-m slow``): with O_TMPFILE
  the temporary has no name, so nothing can be left.
- Dask: a task that SIGKILLs its own worker mid-task (rerun elsewhere; rows equal the
  serial run's), and one that kills every worker (one ClrestirError line).

Takes about 60-80 s on 2 busy cores (the Dask cases about 25 s of it).
"""

from __future__ import annotations

import builtins
import csv
import errno
import io
import json
import os
import random
import resource
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

from clrestir import atomic, imageio
from clrestir.errors import ClrestirError

CHILD = Path(__file__).with_name("fault_child.py")


# --------------------------------------------------------------------------- checks
def temporaries(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*"))


def assert_complete(folder: Path, shape=None) -> int:
    """Every file under ``folder`` is complete; returns how many were checked."""
    from PIL import Image

    assert temporaries(folder) == [], temporaries(folder)
    n = 0
    for p in sorted(folder.rglob("*")):
        if not p.is_file():
            continue
        n += 1
        if p.suffix == ".exr":
            ch = imageio.read_exr(p, verify=True)  # raises on a torn or damaged file
            if shape is not None:
                assert all(a.shape == shape for a in ch.values()), (p, {k: a.shape for k, a in ch.items()})
        elif p.suffix == ".png":
            with Image.open(p) as im:
                im.load()  # decodes every row: a truncated PNG raises here
                if shape is not None and p.parent.name != "" and p.name not in ("pareto.png", "stages.png"):
                    assert im.size == (shape[1], shape[0]), (p, im.size)
        elif p.suffix == ".txt":
            i = int(p.stem[1:])
            assert p.read_text() == f"frame {i}\n" * 50, p
        elif p.suffix == ".csv":
            rows = list(csv.DictReader(io.StringIO(p.read_text())))
            assert rows and all(None not in r.values() for r in rows), p
        elif p.suffix == ".md":
            assert p.read_text().endswith("\n"), p
    return n


# --------------------------------------------------------------------------- signal flood
def _flood(tmp_path, mode: str, wanted: int = 300, seed: int = 1):
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.Popen([sys.executable, str(CHILD), str(out), mode, str(wanted)], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready", p.communicate()[1]
        rng = random.Random(seed)
        sent = 0
        deadline = time.time() + 60
        while p.poll() is None and time.time() < deadline:
            time.sleep(rng.uniform(0, 0.004))
            try:
                os.kill(p.pid, signal.SIGINT if sent % 2 == 0 else signal.SIGTERM)
            except ProcessLookupError:
                break
            sent += 1
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    assert lines, stderr
    counts = json.loads(lines[-1])
    assert counts["SIGINT"] + counts["SIGTERM"] >= wanted, counts
    return out, counts, sent


@pytest.mark.parametrize("mode", ["atomic", "named"])
def test_signal_flood_leaves_only_complete_files(tmp_path, mode):
    """300 SIGINT/SIGTERM at random moments of EXR, PNG and text writes (new files and
    a replaced one): no temporary left, every file complete. ``named``: the fallback
    for systems without O_TMPFILE, where a leak would be visible as a file."""
    out, counts, sent = _flood(tmp_path, mode)
    # Power: enough signals landed inside the critical windows for a bug there to show.
    assert counts["deferred"] >= 20, counts
    n = assert_complete(out, (8, 6))
    # files were written (an interrupted iteration still publishes the files it finished),
    # and every uninterrupted iteration left its three
    assert n >= 1 and n >= 3 * counts["completed"], (n, counts)
    print(f"{mode}: {sent} signals sent, {counts} -> {n} complete files, no temporaries")


def test_signal_flood_negative_control_old_writer_leaks(tmp_path):
    """The same flood against the writer before issue 23 (temporary created outside
    the try, interruptible cleanup) leaves temporaries: the check above can fail."""
    out, counts, sent = _flood(tmp_path, "naive")
    left = temporaries(out)
    print(f"naive: {sent} signals, {counts}: {len(left)} temporaries left")
    assert left, f"no temporary left by the old writer after {sent} signals: the flood lacks power"


def _kill9_loop(tmp_path, kills: int, seed: int):
    """Kill the writer loop ``kills`` times. A kill in the microseconds between the
    hidden link and the rename of a *replace* (latest.exr) can leave one complete,
    tagged ``.latest.exr.ct-HOST-PID-*`` file: allowed only in that form, and
    ``atomic.recover`` (what the next write into the folder runs) must remove it."""
    rng = random.Random(seed)
    checked = 0
    orphans = 0
    for k in range(kills):
        out = tmp_path / f"k{k}"
        out.mkdir()
        p = subprocess.Popen([sys.executable, str(CHILD), str(out), "forever", "0"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert p.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.0, 0.3))
        p.kill()
        p.wait()
        left = temporaries(out)
        assert all(n.startswith(f".latest.exr.ct-{atomic._HOST}-{p.pid}-") for n in left), left
        for n in left:
            imageio.read_exr(out / n, verify=True)  # complete, only not yet renamed
        orphans += len(left)
        assert sorted(atomic.recover(out)) == left
        checked += assert_complete(out, (8, 6))
    print(f"{kills} kills: {checked} complete files, {orphans} orphaned replace links recovered")
    return checked


@pytest.mark.skipif(not hasattr(os, "O_TMPFILE"), reason="no O_TMPFILE: a kill -9 can leave a named temporary")
def test_kill9_at_random_moments_leaves_no_temporary(tmp_path):
    """12 kill -9 at random delays into the writer loop: only complete files."""
    assert _kill9_loop(tmp_path, 12, seed=9) > 0


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "O_TMPFILE"), reason="no O_TMPFILE")
def test_kill9_many(tmp_path):
    assert _kill9_loop(tmp_path, 40, seed=19) > 0


def test_recover_removes_only_dead_writers_temporaries(tmp_path):
    """Tagged leftovers of a dead process on this host go; a live writer's (ours),
    another host's and untagged hidden files stay."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    names = {f".a.exr.ct-{atomic._HOST}-{dead}-x1.exr": False, f".a.exr.ct-{atomic._HOST}-{os.getpid()}-x2.exr": True,
             f".a.exr.ct-000000-{dead}-x3.exr": True, ".hidden": True, "a.exr": True}
    for n in names:
        (tmp_path / n).write_bytes(b"x")
    assert atomic.recover(tmp_path) == [n for n, keep in names.items() if not keep]
    assert sorted(os.listdir(tmp_path)) == sorted(n for n, keep in names.items() if keep)


# --------------------------------------------------------------------------- full disk, read-only
@contextmanager
def _tmpfs(path: Path, options: str):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({(r.stderr or r.stdout).strip() or 'mount failed'}); "
                    "the RLIMIT_FSIZE and open-shim tests cover the same paths")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def clrestir(*args, env=None, preexec_fn=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "clrestir.cli.main", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env, preexec_fn=preexec_fn)


def _one_line(p, *words, code=2):
    assert p.returncode == code, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("clrestir: error: "), p.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_full_disk_render_is_one_line_and_leaves_nothing(tmp_path):
    with _tmpfs(tmp_path / "full", "size=200k") as d:
        p = clrestir("render", "cornell-box", "--frames", "1", "--resolution", "256x256", "-o", str(d / "full.exr"))
        _one_line(p, str(d / "full.exr"), "No space left on device")
        assert os.listdir(d) == []


def test_full_disk_every_writer(tmp_path):
    """PNG, text, plot and EXR into a tmpfs with 4 KiB left: ClrestirError naming the
    file and ENOSPC; the folder holds exactly what it held before."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img = np.random.default_rng(0).random((96, 96, 3)).astype(np.float32)
    with _tmpfs(tmp_path / "full", "size=200k") as d:
        filler = d / "filler"
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT)  # fill it, then leave a few KiB
        try:
            while os.write(fd, b"\1" * 4096) == 4096:
                pass
        except OSError as err:
            assert err.errno == errno.ENOSPC
        finally:
            os.close(fd)
        os.truncate(filler, filler.stat().st_size - 4096)
        fig, ax = plt.subplots()
        ax.imshow(img)
        writers = {
            "a.exr": lambda p: imageio.write_exr(p, imageio.rgb_channels(img)),
            "a.png": lambda p: imageio.write_png(p, img),
            "a.md": lambda p: atomic.write_text(p, "x" * 20000),
            "plot.png": lambda p: atomic.save_figure(fig, p, dpi=200),
        }
        for named in (False, True):
            atomic._NO_TMPFILE = named
            try:
                for name, write in writers.items():
                    with pytest.raises(ClrestirError) as e:
                        write(d / name)
                    assert str(d / name) in str(e.value) and "No space left on device" in str(e.value), e.value
                    assert sorted(os.listdir(d)) == ["filler"], (name, named, os.listdir(d))
            finally:
                atomic._NO_TMPFILE = False
        plt.close(fig)


def test_read_only_file_system(tmp_path):
    with _tmpfs(tmp_path / "ro", "size=200k,ro") as d:
        with pytest.raises(ClrestirError, match="Read-only file system"):
            atomic.write_text(d / "a.md", "x")
        p = clrestir("render", "cornell-box", "--frames", "1", "--resolution", "8x8", "-o", str(d / "a.exr"))
        _one_line(p, str(d / "a.exr"), "Read-only file system")


@contextmanager
def _file_size_limit(nbytes):
    """RLIMIT_FSIZE (soft) of this process lowered to ``nbytes``: every write past it
    fails with EFBIG, C++ writers included (SIGXFSZ ignored, or it would kill us)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old)


@pytest.mark.parametrize("named", [False, True], ids=["tmpfile", "named"])
@pytest.mark.parametrize("limit", [0, 1000, 20000])
def test_file_size_limit_in_the_exr_writer(tmp_path, monkeypatch, limit, named):
    """No root needed: RLIMIT_FSIZE makes OpenEXR's own C++ writes fail (EFBIG) at
    ``limit`` bytes: one ClrestirError naming the file and the cause, nothing left."""
    monkeypatch.setattr(atomic, "_NO_TMPFILE", named)
    img = np.random.default_rng(2).random((64, 64, 3)).astype(np.float32)
    out = tmp_path / "a.exr"
    with pytest.raises(ClrestirError) as e:
        with _file_size_limit(limit):
            imageio.write_exr(out, imageio.rgb_channels(img))
    assert str(e.value).startswith(f"{out}: cannot write") and "File too large" in str(e.value), e.value
    assert "\n" not in str(e.value)
    assert os.listdir(tmp_path) == []
    imageio.write_exr(out, imageio.rgb_channels(img))  # control: no limit, it works
    assert os.listdir(tmp_path) == ["a.exr"]


class _FailingFile:
    """A file object that raises OSError(code) once ``budget`` bytes were written."""

    def __init__(self, f, budget: list, code: int):
        self._f, self._budget, self._code = f, budget, code

    def write(self, data):
        if len(data) > self._budget[0]:
            raise OSError(self._code, os.strerror(self._code))
        self._budget[0] -= len(data)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()

    def __iter__(self):
        return iter(self._f)


@contextmanager
def failing_writes(monkeypatch, folder: Path, after: int, code: int):
    """Writes to files under ``folder`` (or to an O_TMPFILE via /proc) fail with
    ``code`` after ``after`` bytes; other files are untouched."""
    real_open = builtins.open
    budget = [after]

    def shim(file, mode="r", *a, **kw):
        f = real_open(file, mode, *a, **kw)
        target = str(file)
        if any(c in mode for c in "wax+") and (target.startswith(str(folder)) or target.startswith("/proc/self/fd/")):
            return _FailingFile(f, budget, code)
        return f

    monkeypatch.setattr(builtins, "open", shim)
    monkeypatch.setattr(io, "open", shim)
    yield


@pytest.mark.parametrize("named", [False, True], ids=["tmpfile", "named"])
@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EACCES], ids=errno.errorcode.get)
@pytest.mark.parametrize("after", [0, 1, 100, 5000])
def test_open_shim_write_errors(tmp_path, monkeypatch, after, code, named):
    """Where no tmpfs can be mounted: the Python-level writers (PNG, text, plot) see
    OSError after ``after`` bytes; one ClrestirError naming the file and the cause,
    nothing left (``named``: a named temporary, so a leak would be visible)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setattr(atomic, "_NO_TMPFILE", named)
    img = np.random.default_rng(1).random((64, 64, 3)).astype(np.float32)
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    writers = {"a.png": lambda p: imageio.write_png(p, img), "a.csv": lambda p: atomic.write_text(p, "a,b\n" * 5000),
               "p.png": lambda p: atomic.save_figure(fig, p)}
    try:
        for name, write in writers.items():
            with failing_writes(monkeypatch, tmp_path, after, code):
                with pytest.raises(ClrestirError) as e:
                    write(tmp_path / name)
            monkeypatch.undo()
            monkeypatch.setattr(atomic, "_NO_TMPFILE", named)
            assert str(tmp_path / name) in str(e.value) and os.strerror(code) in str(e.value), e.value
            assert os.listdir(tmp_path) == [], os.listdir(tmp_path)
        # control: without the shim the same writers succeed
        for name, write in writers.items():
            write(tmp_path / name)
        assert sorted(os.listdir(tmp_path)) == sorted(writers)
    finally:
        plt.close(fig)


@pytest.mark.parametrize("named", [False, True], ids=["tmpfile", "named"])
def test_target_becomes_a_folder_during_the_write(tmp_path, monkeypatch, named):
    """EISDIR at publish time (something made a folder of the target meanwhile)."""
    monkeypatch.setattr(atomic, "_NO_TMPFILE", named)
    target = tmp_path / "a.md"
    with pytest.raises(ClrestirError, match="Is a directory") as e:
        with atomic.atomic_path(target, ".md") as tmp:
            tmp.write_text("x")
            target.mkdir()
    assert str(target) in str(e.value)
    assert sorted(os.listdir(tmp_path)) == ["a.md"] and target.is_dir()
    with pytest.raises(ClrestirError, match="is a folder"):
        atomic.write_text(target, "x")


# --------------------------------------------------------------------------- reference cache
def test_reference_cache_never_reads_a_torn_entry(tmp_path, capsys):
    """A truncated, bit-flipped, wrong-size or checksum-less entry is recomputed with
    a one-line warning; a valid entry is read back without recomputing (control)."""
    import OpenEXR

    from clrestir import sweep

    scene = sweep.load_sweep_scene("cornell-box")
    res = (6, 4)
    rng = np.random.default_rng(3)
    calls = []

    def compute():
        calls.append(1)
        return {k: rng.random((4, 6, 3)).astype(np.float32) for k in ("mean", "stderr", "albedo", "normal", "emission")}

    def load():
        return sweep.load_or_compute_reference("cornell-box", scene, res, 0, 8, tmp_path, compute=compute)

    ref, path, cached = load()
    assert not cached and len(calls) == 1
    good = path.read_bytes()
    ref2, _, cached = load()
    assert cached and len(calls) == 1 and all(np.array_equal(ref[k], ref2[k]) for k in ref)
    assert capsys.readouterr().err == ""

    def wrong_size(p):
        imageio.write_exr(p, {c: np.zeros((4, 5), np.float32) for c in imageio.read_exr(p)})

    def no_checksum(p):
        ch = imageio.read_exr(p)
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, ch) as f:
            f.write(str(p))

    def flip(p):
        b = bytearray(good)
        b[len(b) - 40] ^= 0xFF
        p.write_bytes(bytes(b))

    damages = {"truncated": lambda p: p.write_bytes(good[: len(good) // 2]), "empty": lambda p: p.write_bytes(b""),
               "bit flip": flip, "wrong size": wrong_size, "no checksum": no_checksum}
    for what, damage in damages.items():
        path.write_bytes(good)
        damage(path)
        n = len(calls)
        ref3, _, cached = load()
        err = capsys.readouterr().err
        assert not cached and len(calls) == n + 1, what
        assert len(err.strip().splitlines()) == 1 and "reference cache entry damaged" in err and str(path) in err, (what, err)
        imageio.read_exr(path, verify=True)  # the rewritten entry is valid
        assert temporaries(tmp_path) == []


# --------------------------------------------------------------------------- the CLI, end to end
RENDER = ["render", "cornell-box", "--resolution", "16x12", "--frames", "100000", "--every-frame"]


def _signal_cli(tmp_path, args, sig, delay, ready=None):
    """Start ``clrestir args``, wait until ``ready()`` (or not), sleep ``delay``, send ``sig``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "clrestir.cli.main", *args], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.time() + 120
        while ready is not None and not ready() and p.poll() is None and time.time() < deadline:
            time.sleep(0.02)
        time.sleep(delay)
        if p.poll() is None:
            p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, err


EXPECTED = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}


def _check_cli_exit(rc, err, sig):
    if rc == 0:  # finished before the signal (sweep): a normal success
        assert err.startswith("wrote "), err
        return
    if sig == signal.SIGKILL:
        assert rc == -signal.SIGKILL, (rc, err)
        return
    code, word = EXPECTED[sig]
    assert rc == code, (rc, err)
    assert "Traceback" not in err and word in err, err


def _render_case(tmp_path, sig, delay):
    out = tmp_path / "a.exr"
    rc, err = _signal_cli(tmp_path, [*RENDER, "-o", str(out)], sig, delay,
                          ready=lambda: any(n.startswith("a.0001") for n in os.listdir(tmp_path)))
    _check_cli_exit(rc, err, sig)
    n = assert_complete(tmp_path, (12, 16))
    assert n >= 2, os.listdir(tmp_path)  # frames were being written when the signal came


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_cli_render_signal_at_a_random_moment(tmp_path, sig):
    _render_case(tmp_path, sig, random.Random(int(sig)).uniform(0, 0.5))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
@pytest.mark.parametrize("i", range(6))
def test_cli_render_signal_many(tmp_path, sig, i):
    _render_case(tmp_path, sig, random.Random(100 * int(sig) + i).uniform(0, 1.0))


def _sweep_case(tmp_path, sig, delay):
    out, cache = tmp_path / "sweep", tmp_path / "cache"
    args = ["sweep", "cornell-box", "--resolution", "8x8", "--frames", "2", "--reference-spp", "4",
            "--mutations", "0", "--grid", "spatial_neighbors=0,1", "-o", str(out), "--cache-dir", str(cache),
            "--no-progress"]
    # from the moment the command is running (it creates the output folder first)
    rc, err = _signal_cli(tmp_path, args, sig, delay, ready=out.exists)
    _check_cli_exit(rc, err, sig)
    for d in (out, cache):
        if d.exists():
            assert_complete(d, (8, 8))
    return rc


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_cli_sweep_signal_at_a_random_moment(tmp_path, sig):
    """One signal at a random moment of a tiny sweep (startup, reference, tasks or the
    writes): whatever was written is complete, the reference cache entry included."""
    _sweep_case(tmp_path, sig, random.Random(7 + int(sig)).uniform(0.0, 4.0))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
@pytest.mark.parametrize("i", range(6))
def test_cli_sweep_signal_many(tmp_path, sig, i):
    _sweep_case(tmp_path, sig, random.Random(1000 * int(sig) + i).uniform(0.0, 6.0))


# --------------------------------------------------------------------------- Dask: a worker killed mid-task
def test_dask_worker_killed_mid_task_is_retried_and_rows_match_serial(tmp_path, monkeypatch, oidn):
    """The first sweep task SIGKILLs its own worker process mid-task. The scheduler
    reruns it on a live worker; every row (images and errors) equals the serial run's,
    so no row comes from the partial task. Control: the kill really happened (the
    marker), and the serial rows differ between configurations."""
    pytest.importorskip("distributed")
    from clrestir import sweep
    from clrestir.settings import RenderSettings

    kw = dict(frames=2, seeds=1, resolution=(8, 8), base=RenderSettings(mutations=0), reference_spp=4,
              progress=False, cache_dir=tmp_path / "cache")
    grid = {"initial_light_candidates": [1, 8]}
    serial = sweep.run_sweep("cornell-box", grid, **kw)
    marker = str(tmp_path / "killed")
    real = sweep.run_task

    def dying_run_task(*args):  # a local function: cloudpickle ships it by value
        import os as _os
        import signal as _signal
        import time as _time

        if not _os.path.exists(marker):
            open(marker, "w").close()
            _time.sleep(0.2)  # mid-task: the worker has started it
            _os.kill(_os.getpid(), _signal.SIGKILL)
        return real(*args)

    monkeypatch.setattr(sweep, "run_task", dying_run_task)
    dist = sweep.run_sweep("cornell-box", grid, workers=2, out_dir=tmp_path / "out", **kw)
    assert os.path.exists(marker), "the fault was not injected"
    assert [r["label"] for r in dist] == [r["label"] for r in serial]
    for a, b in zip(serial, dist):
        assert np.array_equal(a["images"][0], b["images"][0]), a["label"]
        for k in ("mse", "relmse", "flip"):
            assert a[k] == b[k], (a["label"], k)
    assert not np.array_equal(serial[0]["images"][0], serial[1]["images"][0])
    assert_complete(tmp_path / "out", (8, 8))


def _always_dies():
    import os as _os
    import signal as _signal

    _os.kill(_os.getpid(), _signal.SIGKILL)


def test_dask_task_whose_worker_always_dies_is_one_line(monkeypatch):
    """A task that kills every worker it runs on fails, after the allowed retries, as
    one ClrestirError naming the task (not a hang, not a Dask traceback)."""
    pytest.importorskip("distributed")
    import dask

    from clrestir import distributed

    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with distributed.executor(workers=1) as ex:
            with pytest.raises(ClrestirError) as e:
                ex.map([(_always_dies,)], progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "task 0 of 1 (_always_dies)" in msg and "worker died" in msg, msg


# --------------------------------------------------------------------------- the deferral itself
def test_deferred_signals_delivers_after_the_body_and_restores_handlers():
    """A SIGINT or SIGTERM sent inside the section raises only after it; the handlers
    are the original ones afterwards. Control: the same kill outside raises at once."""
    def term(signum, frame):
        raise atomic.Terminated()

    old = signal.signal(signal.SIGTERM, term)
    try:
        for sig, exc in ((signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, atomic.Terminated)):
            before = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
            reached = []
            with pytest.raises(exc):
                with atomic.deferred_signals():
                    os.kill(os.getpid(), sig)
                    for _ in range(1000):  # many eval-breaker checks: the handler would have run
                        time.sleep(0)
                    reached.append(True)
            assert reached == [True]
            assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
            reached.clear()
            with pytest.raises(exc):  # control: not deferred outside the section
                os.kill(os.getpid(), sig)
                for _ in range(1000):
                    time.sleep(0)
                reached.append(True)
            assert reached == []
    finally:
        signal.signal(signal.SIGTERM, old)
