"""Image output: multi-channel EXR (OpenEXR 3.x) and a tonemapped PNG (Pillow).

Every file is written to a temporary name in the target folder and renamed into
place, so a failed or interrupted run never leaves a truncated file.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import ClrestirError


def check_output_file(path) -> Path:
    """Raise a one-line ClrestirError naming ``path`` unless a file can be written
    there: its folder exists, is a folder, and accepts a new file (tried for real:
    ``os.access`` says yes for root in read-only places such as /proc), and ``path``
    is not a folder or another non-file. Call it before any work."""
    path, folder = _check_target(path)
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".check", dir=folder)
    except OSError as err:
        raise ClrestirError(f"{path}: cannot create files in {folder} ({err.strerror or err})") from None
    os.close(fd)
    os.unlink(probe)
    return path


def _check_target(path) -> tuple[Path, Path]:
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
    try:
        probe = tempfile.mkdtemp(prefix=".clrestir-check-", dir=base)
    except OSError as err:
        raise ClrestirError(f"{folder}: cannot create files in {base} ({err.strerror or err})") from None
    os.rmdir(probe)
    return folder


@contextmanager
def atomic_path(path: Path, suffix: str):
    """Yield a temporary path next to ``path``; rename it to ``path`` on success."""
    path, folder = _check_target(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    except OSError as err:
        raise ClrestirError(f"{path}: cannot create files in {folder} ({err.strerror or err})") from None
    # Everything after mkstemp is inside the try: a Ctrl-C (KeyboardInterrupt) can land
    # on any line, and the temporary file must not outlive it (tests/test_cli.py).
    try:
        os.close(fd)
        # mkstemp creates 0600; give the final file the permissions open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Write named float32 channels of shape (H, W) as one EXR (e.g. "R", "G", "B",
    "albedo.R", "normal.X", "depth.Z")."""
    import OpenEXR

    # OpenEXR refuses float64 and writes non-contiguous (flipped) views wrongly
    # without an error: always hand it fresh contiguous float32 arrays.
    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(Path(path), ".exr") as tmp:
        with OpenEXR.File(header, data) as f:
            f.write(str(tmp))


def read_exr(path) -> dict[str, np.ndarray]:
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {k: np.array(v.pixels) for k, v in f.channels().items()}


def rgb_channels(img: np.ndarray, prefix: str = "") -> dict[str, np.ndarray]:
    p = f"{prefix}." if prefix else ""
    return {f"{p}R": img[..., 0], f"{p}G": img[..., 1], f"{p}B": img[..., 2]}


def tonemap(img: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB -> 8-bit sRGB: exposure scale, clamp, sRGB transfer curve."""
    x = np.clip(np.nan_to_num(img[..., :3] * (2.0**exposure), nan=0.0, posinf=1.0), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (srgb * 255.0 + 0.5).astype(np.uint8)


def write_png(path, img: np.ndarray, exposure: float = 0.0) -> None:
    from PIL import Image

    with atomic_path(Path(path), ".png") as tmp:
        Image.fromarray(tonemap(img, exposure)).save(tmp, format="PNG")
