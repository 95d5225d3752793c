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


@contextmanager
def atomic_path(path: Path, suffix: str):
    """Yield a temporary path next to ``path``; rename it to ``path`` on success."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ClrestirError(f"{path}: output folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise ClrestirError(f"{path}: output folder {folder} is not writable")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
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
