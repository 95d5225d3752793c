"""The one way clrestir writes an output file: complete or absent, never torn.

``atomic_path(path)`` yields a path to write the whole file to and publishes it under
``path`` only after the writer returned, the data reached the disk (fsync) and the
name was swapped in by one rename. Every output goes through it: EXR and PNG
(clrestir.imageio), CSV and Markdown (``write_text``), plots (``save_figure``), the
reference cache (clrestir.sweep) and the benchmark reports.

What holds, and why:

- **Interrupts (SIGINT, SIGTERM) at any moment.** Creating the temporary, publishing
  it and removing it are each done with SIGINT and SIGTERM *deferred*
  (``deferred_signals``): a signal that arrives then is recorded and delivered, as
  KeyboardInterrupt (or ``Terminated``, which the CLI's SIGTERM handler raises),
  right after the step, where the ``try`` around the whole write sees it.
  The write itself stays interruptible (a long EXR write is not delayed). So there is
  no instant at which a temporary exists that no cleanup will remove: the bug of
  issue 23 was a SIGINT landing between ``mkstemp`` and the ``try``, or inside the
  cleanup itself. Live temporaries are also recorded, and ``discard_all()`` (called by
  the CLI on an interrupt and at exit) removes any that a frame still held.
- **kill -9 at any moment.** Nothing can run after SIGKILL, so on Linux the temporary
  has no name at all: it is an ``O_TMPFILE`` inode in the target folder, written
  through ``/proc/self/fd/N`` and linked into the folder only when complete; a killed
  process leaves nothing (the kernel frees the inode). Replacing an existing file
  needs a named link for the few microseconds between ``linkat`` and ``rename``; that
  is the only window in which a kill -9 can leave a ``.NAME.*`` file (a complete one).
  Where ``O_TMPFILE`` is missing (macOS, Windows, some network or overlay file
  systems) the temporary is a hidden named file ``.NAME.ct-HOST-PID-<random>SUFFIX``
  beside the target, which only a kill -9 can leave behind. Such leftovers name their
  writer; ``recover`` (run before the first write into a folder) removes those whose
  process is gone, as a storage engine's recovery removes orphans at start-up.
- **Errors** (ENOSPC, EDQUOT, EFBIG, EIO, EACCES, EROFS, EISDIR, ...) become one
  ClrestirError naming the file and the cause; the temporary is removed first.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import signal
import socket
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import ClrestirError


class Terminated(KeyboardInterrupt):
    """Raised by the CLI's SIGTERM handler. A KeyboardInterrupt, so every cleanup that
    an interrupt runs (here, in click, in tqdm) runs for a SIGTERM too."""


_DEFERRED = {signal.SIGINT, signal.SIGTERM}
#: live temporaries: name -> None (named files only; O_TMPFILE ones have no name)
_LIVE: dict[str, None] = {}
_LIVE_LOCK = threading.Lock()


#: signals that arrived inside a critical section and were delivered after it (tests)
DEFERRED_COUNT = [0]


@contextmanager
def deferred_signals():
    """Run the body with SIGINT and SIGTERM deferred: a signal that arrives meanwhile
    is recorded and delivered (its previous handler called: KeyboardInterrupt,
    ``Terminated``) right after the body.

    Done with Python-level handlers, not ``pthread_sigmask``: a process-directed
    signal goes to any thread that does not block it (OpenEXR's and PoCL's worker
    threads), and CPython then runs the Python handler in the main thread, mask or
    not. Python runs signal handlers only in the main thread, so elsewhere (a Dask
    worker thread) no interrupt can land in the body and there is nothing to defer.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def record(signum, frame):
        got.append(signum)

    previous = {}
    try:
        for s in _DEFERRED:
            # None: a handler not installed from Python (an embedding host's): it
            # could not be put back, so that signal is left alone.
            if signal.getsignal(s) is not None:
                previous[s] = signal.signal(s, record)
        yield
    finally:
        # signal.signal runs pending handlers first; one restored already may raise,
        # which must not leave another signal on ``record`` for good: retry, raise after.
        raised = None
        for s, h in previous.items():
            for _ in range(8):  # each pending signal runs its handler once: a few tries at most
                try:
                    signal.signal(s, h)
                    break
                except (KeyboardInterrupt, SystemExit) as err:  # a handler ran: re-raised below
                    raised = raised or err
        if raised is not None and not got:
            raise raised
        if got:
            DEFERRED_COUNT[0] += len(got)
            _deliver(got[0], previous.get(got[0]))


def _deliver(signum: int, handler) -> None:
    """Call what ``signum`` would have run had it not been deferred."""
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL or handler is None:
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)  # the default action (terminate), now


def cause(err: BaseException) -> str:
    """The OS reason of an error, in words ("No space left on device")."""
    if isinstance(err, OSError) and err.errno is not None:
        return os.strerror(err.errno)
    text = " ".join(str(err).split())
    # OpenEXR's RuntimeError quotes the OS message after its own; prefer the OS part.
    for code in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.EROFS, errno.EACCES, errno.EPERM,
                 errno.EISDIR, errno.ENOENT):
        if os.strerror(code) in text:
            return os.strerror(code)
    return text or type(err).__name__


def check_target(path) -> tuple[Path, Path]:
    """(path, folder) after checking that a file can be placed at ``path``."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.exists():
        raise ClrestirError(f"{path}: output folder {folder} does not exist")
    if not folder.is_dir():
        raise ClrestirError(f"{path}: {folder} is not a folder")
    if path.is_dir():
        raise ClrestirError(f"{path}: is a folder, not a file name")
    if path.exists() and not path.is_file():
        raise ClrestirError(f"{path}: exists and is not a regular file")
    return path, folder


def _probe(folder: Path, prefix: str, what) -> None:
    """Create and remove a file in ``folder`` (for real: ``os.access`` says yes for
    root in read-only places such as /proc); signals deferred so no probe is left."""
    with deferred_signals():
        try:
            flag = getattr(os, "O_TMPFILE", 0)
            if flag and not _NO_TMPFILE:  # unnamed: even a kill -9 cannot leave the probe
                try:
                    os.close(os.open(folder, flag | os.O_WRONLY, 0o600))
                    return
                except OSError as err:
                    if err.errno not in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT):
                        raise
            fd, probe = tempfile.mkstemp(prefix=prefix + _tag(), suffix=".check", dir=folder)
        except OSError as err:
            raise ClrestirError(f"{what}: cannot create files in {folder} ({cause(err)})") from None
        os.close(fd)
        os.unlink(probe)


def check_output_file(path) -> Path:
    """Raise a one-line ClrestirError naming ``path`` unless a file can be written
    there: its folder exists, is a folder, and accepts a new file, and ``path`` is not
    a folder or another non-file. Call it before any work."""
    path, folder = check_target(path)
    _probe(folder, f".{path.name}.", path)
    return path


def check_output_folder(folder) -> Path:
    """Like check_output_file for a folder that will be created if absent: it is not
    a file, and its nearest existing ancestor is a folder that accepts new entries."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ClrestirError(f"{folder}: exists and is not a folder")
    base = folder
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ClrestirError(f"{folder}: {base} is not a folder")
    _probe(base, ".clrestir-check-", folder)
    return folder


# --------------------------------------------------------------------------- temporaries
# Every named temporary carries its writer: ``.NAME.ct-HOST-PID-<random>SUFFIX``, so a
# later run can tell the leftovers of a killed writer from a live writer's file.
_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:6]
_STALE = re.compile(r"^\..*\.ct-([0-9a-f]{6})-(\d+)-[^/]*$")
_RECOVERED: set = set()


def _tag() -> str:
    return f"ct-{_HOST}-{os.getpid()}-"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: someone else's live process
        return True
    return True


def recover(folder) -> list[str]:
    """Remove the named temporaries that writers on this host left when they were
    killed (kill -9 in the microseconds of a replace, or anywhere where O_TMPFILE is
    missing): hidden files tagged with a host and a process id that no longer runs.
    Run once per folder per process, before its first write there. Returns the names."""
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        m = _STALE.match(name)
        if m and m.group(1) == _HOST and not _alive(int(m.group(2))):
            try:
                os.unlink(os.path.join(folder, name))
                removed.append(name)
            except OSError:
                pass
    return removed


def _fsync_folder(folder: Path) -> None:
    """Make the new name durable (a rename is only on disk once its folder is)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot fsync a folder; the data is synced
        pass
    finally:
        os.close(fd)


def _unlink(name: str) -> None:
    try:
        os.unlink(name)
    except FileNotFoundError:
        pass
    with _LIVE_LOCK:
        _LIVE.pop(name, None)


def _named(folder: Path, path: Path, suffix: str) -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{_tag()}", suffix=suffix, dir=folder)
    with _LIVE_LOCK:
        _LIVE[tmp] = None
    os.close(fd)
    # mkstemp creates 0600; give the final file the permissions open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return tmp


class _Temp:
    """A temporary for ``path``: an unnamed O_TMPFILE inode where the OS has them,
    else a hidden named file. Only ever used with signals deferred."""

    def __init__(self, path: Path, folder: Path, suffix: str):
        self.path, self.folder, self.suffix = path, folder, suffix
        self.fd = None
        self.name = None
        flag = getattr(os, "O_TMPFILE", 0)
        if flag and os.path.isdir("/proc/self/fd") and not _NO_TMPFILE:
            try:
                self.fd = os.open(folder, flag | os.O_RDWR, 0o666)
            except OSError as err:
                if err.errno not in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT):
                    raise
        if self.fd is None:
            self.name = _named(folder, path, suffix)

    @property
    def write_path(self) -> Path:
        return Path(f"/proc/self/fd/{self.fd}") if self.fd is not None else Path(self.name)

    def commit(self) -> None:
        if self.fd is not None:
            os.fsync(self.fd)
            dfd = os.open(self.folder, os.O_RDONLY)
            try:
                try:  # a new file: one linkat, no name before it is complete
                    os.link(f"/proc/self/fd/{self.fd}", self.path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
                except FileExistsError:  # replacing: link a hidden name, rename over the old file
                    base = f".{self.path.name}.{_tag()}{os.urandom(6).hex()}{self.suffix}"
                    self.name = str(self.folder / base)
                    with _LIVE_LOCK:
                        _LIVE[self.name] = None
                    os.link(f"/proc/self/fd/{self.fd}", base, src_dir_fd=dfd, dst_dir_fd=dfd)
                    os.replace(self.name, self.path)
                    with _LIVE_LOCK:
                        _LIVE.pop(self.name, None)
                    self.name = None
            finally:
                os.close(dfd)
            os.close(self.fd)
            self.fd = None
        else:
            fd = os.open(self.name, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(self.name, self.path)
            with _LIVE_LOCK:
                _LIVE.pop(self.name, None)
            self.name = None
        _fsync_folder(self.folder)

    def discard(self) -> None:
        if self.name is not None:
            _unlink(self.name)
            self.name = None
        if self.fd is not None:
            os.close(self.fd)  # an unnamed inode: closing it frees it
            self.fd = None


#: set True (tests, or CLRESTIR_NO_TMPFILE=1) to use named temporaries even on Linux
_NO_TMPFILE = os.environ.get("CLRESTIR_NO_TMPFILE", "") not in ("", "0")


@contextmanager
def atomic_path(path, suffix: str = ""):
    """Yield a path to write the whole of ``path`` to; publish it on success.

    The writer must open the yielded path by name and write the complete file (any
    writer that takes a file name: OpenEXR, Pillow, matplotlib, ``Path.write_text``).
    On any exception, KeyboardInterrupt included, nothing is published and nothing is
    left; an OSError (from the writer, the fsync or the rename) is raised as one
    ClrestirError naming ``path`` and the cause.
    """
    path, folder = check_target(path)
    key = os.path.realpath(folder)
    if key not in _RECOVERED:
        _RECOVERED.add(key)
        recover(folder)
    tmp = None
    try:
        with deferred_signals():
            try:
                tmp = _Temp(path, folder, suffix)
            except OSError as err:
                raise ClrestirError(f"{path}: cannot create files in {folder} ({cause(err)})") from None
        yield tmp.write_path
        with deferred_signals():
            tmp.commit()
            tmp = None
    except BaseException as err:
        with deferred_signals():  # the cleanup itself cannot be interrupted
            if tmp is not None:
                tmp.discard()
        if isinstance(err, OSError):
            raise ClrestirError(f"{path}: cannot write ({cause(err)})") from None
        raise


def discard_all() -> None:
    """Remove every named temporary this process still holds (the CLI calls this on
    an interrupt and at exit, for a write whose frame an exception left suspended)."""
    with deferred_signals():
        with _LIVE_LOCK:
            names = list(_LIVE)
        for name in names:
            _unlink(name)


def write_text(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    path = Path(path)
    with atomic_path(path, path.suffix) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes(path, data: bytes) -> None:
    path = Path(path)
    with atomic_path(path, path.suffix) as tmp:
        tmp.write_bytes(data)


def save_figure(fig, path, **kw) -> None:
    """``fig.savefig`` to ``path`` atomically, as PNG unless ``format`` says otherwise."""
    path = Path(path)
    kw.setdefault("format", (path.suffix.lstrip(".") or "png").lower())
    with atomic_path(path, path.suffix) as tmp:
        fig.savefig(tmp, **kw)


def copy_file(src, dst) -> None:
    """Copy ``src`` to ``dst`` atomically (e.g. a plot into docs/img)."""
    write_bytes(dst, Path(src).read_bytes())


import atexit  # noqa: E402

atexit.register(discard_all)
