"""Image output: multi-channel EXR (OpenEXR 3.x) and a tonemapped PNG (Pillow).

Every file goes through ``clrestir.atomic.atomic_path``: complete or absent under
interrupts, kills and full disks, and one ClrestirError line naming the file and the
cause on a write error. Each EXR carries a SHA-256 of its pixels in the header
attribute ``clrestir_sha256``, so ``read_exr(path, verify=True)`` can tell a damaged
file (a torn cache entry, a bit flip) from a valid one.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from .atomic import atomic_path, cause, check_output_file, check_output_folder  # noqa: F401  (re-exported)
from .errors import ClrestirError

CHECKSUM_ATTR = "clrestir_sha256"


def pixel_digest(channels: dict[str, np.ndarray]) -> str:
    """SHA-256 over the channel names, shapes, dtypes and float32 bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(channels):
        a = np.ascontiguousarray(channels[name], dtype=np.float32)
        h.update(f"{name}:{a.shape}:".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Write named float32 channels of shape (H, W) as one EXR (e.g. "R", "G", "B",
    "albedo.R", "normal.X", "depth.Z")."""
    import OpenEXR

    # OpenEXR refuses float64 and writes non-contiguous (flipped) views wrongly
    # without an error: always hand it fresh contiguous float32 arrays.
    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              CHECKSUM_ATTR: pixel_digest(data)}
    with atomic_path(Path(path), ".exr") as tmp:
        try:
            with OpenEXR.File(header, data) as f:
                f.write(str(tmp))
        except RuntimeError as err:  # OpenEXR reports an OS write error as RuntimeError
            raise ClrestirError(f"{path}: cannot write ({cause(err)})") from None


def read_exr(path, verify: bool = False) -> dict[str, np.ndarray]:
    """The channels of an EXR as float32 arrays. ``verify``: raise ClrestirError unless
    the file carries the pixel checksum write_exr stores and the pixels match it."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            chans = {k: np.array(v.pixels) for k, v in f.channels().items()}
            stored = f.header().get(CHECKSUM_ATTR) if verify else None
    except (RuntimeError, OSError, ValueError) as err:
        raise ClrestirError(f"{path}: not a readable EXR ({cause(err)})") from None
    if verify:
        if stored is None:
            raise ClrestirError(f"{path}: no {CHECKSUM_ATTR} checksum in the header")
        if stored != pixel_digest(chans):
            raise ClrestirError(f"{path}: pixel checksum mismatch (damaged file)")
    return chans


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
