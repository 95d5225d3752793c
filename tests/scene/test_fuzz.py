"""Bad input, fuzzed: truncated and corrupted scene files must load to a valid Scene
or raise a one-line SceneError naming the file; never another exception, a hang or a
MemoryError.

Sources: the third-party scenes in ../shared/scenes and Debian's assimp-testmodels
(files under /usr/share/assimp/models; install with ``apt-get install
assimp-testmodels``, listed in .ci/apt-packages.txt). Each load runs in a child process (forkserver)
with an address-space limit and a wall-clock timeout, so a hang or a runaway
allocation fails the case instead of hanging CI. Corruptions use fixed seeds.
Default: ~60 cases; ``pytest -m slow`` runs a few hundred.
"""

from __future__ import annotations

import multiprocessing as mp
import random
import resource
import shutil
from pathlib import Path

import pytest

from conftest import SHARED_SCENES

ASSIMP = Path("/usr/share/assimp/models")
EXTS = (".obj", ".ply", ".gltf", ".glb")
TIMEOUT_S = 30.0
MEM_LIMIT = 3 << 30  # bytes of address space for a child (a runaway allocation -> MemoryError)
MAX_BYTES = 1 << 20  # files larger than this are fuzzed only in `slow`

MODES = ("truncate", "flip", "garbage", "insert", "zero")


def _sources(root: Path) -> list[Path]:
    if not root.is_dir():
        return []
    return sorted(p for p in root.rglob("*") if p.suffix.lower() in EXTS and p.is_file())


def _assimp_sources():
    return [p for p in _sources(ASSIMP) if "/invalid/" not in str(p) or p.stat().st_size > 0]


def corrupt(data: bytes, mode: str, seed: int) -> bytes:
    """Deterministic corruption of ``data`` (fixed ``seed``)."""
    rng = random.Random(seed)
    n = len(data)
    if n == 0:
        return b"\xff" * rng.randint(1, 64)
    if mode == "truncate":
        return data[: rng.randrange(0, n)]
    b = bytearray(data)
    if mode == "flip":
        for _ in range(max(1, n // 200)):
            i = rng.randrange(n)
            b[i] ^= 1 << rng.randrange(8)
    elif mode == "garbage":
        i = rng.randrange(n)
        k = min(n - i, rng.randint(1, 256))
        b[i : i + k] = bytes(rng.randrange(256) for _ in range(k))
    elif mode == "insert":
        i = rng.randrange(n)
        pick = rng.choice([b"-1e309 ", b"nan ", b"99999999999 ", b"\x00", b"{[\"", b"f 1 2 99999999\n",
                           b"\xef\xbb\xbf", b"\"count\": 4000000000,", b"element vertex 2000000000\n"])
        b[i:i] = pick
    elif mode == "zero":
        i = rng.randrange(n)
        k = min(n - i, rng.randint(1, 512))
        b[i : i + k] = bytes(k)
    return bytes(b)


def _child(path: str, conn, loader: str | None = None):
    try:
        resource.setrlimit(resource.RLIMIT_AS, (MEM_LIMIT, MEM_LIMIT))
    except (ValueError, OSError):
        pass
    from clrestir.errors import SceneError
    from clrestir.scene import load_scene
    from clrestir.scene.model import Scene

    load = load_scene if loader is None else _CONTROL_LOADERS[loader]
    try:
        sc = load(path)
        ok = isinstance(sc, Scene) and sc.triangle_count > 0
        conn.send(("scene" if ok else "bad-scene", f"{type(sc).__name__} with {getattr(sc, 'triangle_count', '?')} tris"))
    except SceneError as err:
        conn.send(("scene-error", str(err)))
    except MemoryError:
        conn.send(("other", "MemoryError"))
    except BaseException as err:  # noqa: BLE001 - the test reports what escaped
        conn.send(("other", f"{type(err).__name__}: {err}"))
    finally:
        conn.close()


# Loaders for the harness's negative controls, by name: the child runs in a fresh
# forkserver process, so a monkeypatch in the test process would not reach it.
_CONTROL_LOADERS = {
    "hang": lambda p: __import__("time").sleep(60),
    "index-error": lambda p: [][1],
    "runaway-allocation": lambda p: bytearray(MEM_LIMIT * 2),
}


def _context():
    """A forkserver context. The children are forked from a clean server process, not
    from the test worker: under pytest-xdist a worker holds PoCL's thread pool, and a
    child forked from a multi-threaded process can inherit locks held by other threads
    (seen as 'SystemError: error return without exception set' in a few PLY cases).
    The server preloads the scene loaders so that each child starts in milliseconds."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["clrestir.errors", "clrestir.scene", "clrestir.scene.model", "trimesh"])
    return ctx


def load_isolated(path: Path, timeout: float = TIMEOUT_S, loader: str | None = None) -> tuple[str, str]:
    """(kind, detail) of ``load_scene(path)`` (or a control loader of
    ``_CONTROL_LOADERS``) in a child process; kind 'hang' on timeout, 'crash' when the
    child died without an answer."""
    ctx = _context()
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(str(path), send, loader))
    p.start()
    send.close()
    if not recv.poll(timeout):
        p.kill()
        p.join()
        return "hang", f"no answer within {timeout:.0f} s"
    try:
        kind, detail = recv.recv()
    except EOFError:
        kind, detail = "crash", "child died"
    p.join(5)
    if p.exitcode not in (0, None) and kind not in ("scene", "scene-error", "bad-scene", "other"):
        kind, detail = "crash", f"exit code {p.exitcode}"
    return kind, detail


def check_outcome(path: Path, kind: str, detail: str):
    assert kind in ("scene", "scene-error"), f"{path.name}: {kind}: {detail}"
    if kind == "scene-error":
        assert "\n" not in detail, f"multi-line SceneError: {detail!r}"
        assert path.name in detail, f"SceneError does not name the file: {detail!r}"


def _cases(sources: list[Path], per_file: int, base_seed: int):
    out = []
    for i, src in enumerate(sources):
        for j in range(per_file):
            mode = MODES[(i + j) % len(MODES)]
            out.append((src, mode, base_seed + 1000 * i + j))
    return out


def _copy_folder(src: Path, dst: Path) -> Path:
    """Copy the file's folder (siblings such as .mtl/.bin/.png) into dst, return the copy of src."""
    dst.mkdir(parents=True, exist_ok=True)
    for p in src.parent.iterdir():
        if p.is_file() and p.stat().st_size <= 8 * MAX_BYTES:
            shutil.copy(p, dst / p.name)
    return dst / src.name


def _run_case(tmp_path: Path, src: Path, mode: str, seed: int):
    target = _copy_folder(src, tmp_path / "scene")
    target.write_bytes(corrupt(src.read_bytes(), mode, seed))
    kind, detail = load_isolated(target)
    check_outcome(target, kind, detail)


def _params(sources, per_file, seed, slow):
    marks = [pytest.mark.slow] if slow else []
    return [
        pytest.param(s, m, k, id=f"{s.parent.name}/{s.name}-{m}-{k}", marks=marks)
        for s, m, k in _cases(sources, per_file, seed)
    ]


SHARED_SOURCES = [p for p in _sources(SHARED_SCENES) if p.stat().st_size <= MAX_BYTES]
SHARED_LARGE = [p for p in _sources(SHARED_SCENES) if p.stat().st_size > MAX_BYTES]
ASSIMP_SOURCES = _assimp_sources()
# default subset: every small shared scene x 4, and 10 assimp files spread over the formats x 3
ASSIMP_PICK = ASSIMP_SOURCES[:: max(1, len(ASSIMP_SOURCES) // 10)][:10]


@pytest.mark.parametrize("src,mode,seed", (_params(SHARED_SOURCES, 4, 1, False)
                                           or [pytest.param(None, None, None, id="shared-scenes-missing")])
                         + _params(SHARED_SOURCES, 16, 50_000, True)
                         + _params(SHARED_LARGE, 2, 90_000, True))
def test_fuzz_shared_scenes(tmp_path, shared_scenes, src, mode, seed):
    _run_case(tmp_path, src, mode, seed)


def _assimp_params():
    if not ASSIMP_SOURCES:
        return [pytest.param(None, None, None, id="assimp-testmodels-missing")]
    return _params(ASSIMP_PICK, 3, 7, False) + _params([s for s in ASSIMP_SOURCES if s not in ASSIMP_PICK], 3, 70_000,
                                                       True)


@pytest.mark.parametrize("src,mode,seed", _assimp_params())
def test_fuzz_assimp_testmodels(tmp_path, src, mode, seed):
    if src is None:
        pytest.skip(f"assimp-testmodels not installed (no {ASSIMP}): apt-get install -y assimp-testmodels")
    _run_case(tmp_path, src, mode, seed)


@pytest.mark.parametrize("src", ASSIMP_PICK or [None], ids=lambda s: s.name if s else "missing")
def test_fuzz_assimp_uncorrupted(src):
    """The unmodified odd-but-valid files obey the same contract."""
    if src is None:
        pytest.skip(f"assimp-testmodels not installed (no {ASSIMP})")
    kind, detail = load_isolated(src)
    check_outcome(src, kind, detail)


def test_fuzz_harness_detects_hang_and_other_exceptions(tmp_path):
    """Negative controls: the isolation reports a hang, a non-SceneError and a runaway
    allocation."""
    f = tmp_path / "x.obj"
    f.write_text("v 0 0 0\n")
    kind, _ = load_isolated(f, timeout=1.0, loader="hang")
    assert kind == "hang"
    kind, detail = load_isolated(f, loader="index-error")
    assert kind == "other" and "IndexError" in detail
    with pytest.raises(AssertionError):
        check_outcome(f, kind, detail)
    kind, detail = load_isolated(f, loader="runaway-allocation")
    assert kind == "other" and "MemoryError" in detail
    kind, detail = load_isolated(f)
    check_outcome(f, kind, detail)  # the real loader on the same file: no control leaks
