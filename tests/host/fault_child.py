"""Child process of tests/host/test_faults.py: write files in a loop through
clrestir.atomic while the parent sends signals, count where they landed.

usage: fault_child.py OUT_DIR MODE SIGNALS
MODE: "atomic" (clrestir.atomic as shipped), "named" (named temporaries, no
O_TMPFILE), "naive" (the pre-issue-23 writer: mkstemp, then try/except; the
negative control), "forever" (atomic, never stops: for kill -9).
Prints "ready" once set up, and a JSON line of counts at the end.
"""

import json
import os
import signal
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from clrestir import atomic, imageio

out, mode, wanted = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
if mode == "named":
    atomic._NO_TMPFILE = True

@contextmanager
def naive_atomic_path(path, suffix=""):
    """clrestir's atomic_path before issue 23: the temporary is created outside the
    try, and the cleanup is interruptible."""
    path, folder = atomic.check_target(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    try:
        os.close(fd)
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


if mode == "naive":
    atomic.atomic_path = naive_atomic_path
    imageio.atomic_path = naive_atomic_path


# The loop's own bookkeeping must not be interrupted (that would end the child, not
# test the writer): a signal outside the writes is held until the next window opens.
window = {"open": False, "pending": []}


def on_signal(signum, frame):
    if not window["open"]:
        window["pending"].append(signum)
        return
    raise atomic.Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


signal.signal(signal.SIGINT, on_signal)
signal.signal(signal.SIGTERM, on_signal)


@contextmanager
def open_window():
    """Signals are raised only in here (one held since the last window first)."""
    window["open"] = True
    try:
        if window["pending"]:
            on_signal(window["pending"].pop(0), None)
        yield
    finally:
        window["open"] = False


img = np.random.default_rng(7).random((8, 6, 3)).astype(np.float32)
got = {"SIGINT": 0, "SIGTERM": 0, "iterations": 0, "completed": 0}
# one write of each kind first: the lazy imports (OpenEXR, Pillow's PNG plugin) must
# not be what a signal interrupts
warm = out / ".warm"
warm.mkdir()
imageio.write_exr(warm / "w.exr", imageio.rgb_channels(img))
imageio.write_png(warm / "w.png", img)
for f in warm.iterdir():
    f.unlink()
warm.rmdir()
print("ready", flush=True)
t_start = time.perf_counter()
i = 0
while mode == "forever" or got["SIGINT"] + got["SIGTERM"] < wanted:
    try:
        with open_window():
            stem = out / f"f{i:05d}"
            imageio.write_exr(f"{stem}.exr", imageio.rgb_channels(img))
            imageio.write_png(f"{stem}.png", img)
            atomic.write_text(f"{stem}.txt", f"frame {i}\n" * 50)
            imageio.write_exr(out / "latest.exr", imageio.rgb_channels(img))  # replaces: the rename path
            got["completed"] += 1
    except atomic.Terminated:
        got["SIGTERM"] += 1
    except KeyboardInterrupt:
        got["SIGINT"] += 1
    i += 1
    got["iterations"] = i
got["seconds"] = time.perf_counter() - t_start
got["deferred"] = atomic.DEFERRED_COUNT[0]
print(json.dumps(got), flush=True)
