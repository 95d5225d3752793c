"""Shared fixtures: one OpenCL device for the whole run (PoCL CPU by default), the
third-party scenes, the optional native libraries (Mitsuba 3, OIDN, Embree) and the
BSDF probe builds (tests/probes.py).

Optional libraries are probed once in a child process (clrestir/optional.py): a test
that needs one that is missing or crashes here is skipped with a reason that names the
fix, instead of aborting the whole run."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
#: Third-party scenes (McGuire's Cornell box, Khronos glTF samples, ...): not part of the
#: repository. Put them in ../shared/scenes beside the checkout, or point
#: CLRESTIR_SHARED_SCENES at the folder.
SHARED_SCENES = Path(os.environ.get("CLRESTIR_SHARED_SCENES") or SHARED / "scenes")
SHARED_SCENES_MISSING = (f"third-party scenes not found at {SHARED_SCENES}: put them in ../shared/scenes "
                         "beside the checkout or set CLRESTIR_SHARED_SCENES to their folder")
TEST_KERNELS = Path(__file__).resolve().parent / "kernels"
#: McGuire's Cornell box under SHARED_SCENES, and the camera the tests view it with.
MCGUIRE_CORNELL = "cornell-box-mcguire/CornellBox-Original.obj"
MCGUIRE_CAMERA = dict(origin=(0.0, 1.0, 6.8), target=(0.0, 1.0, 0.0), up=(0.0, 1.0, 0.0), fov=19.5)


def require_shared_scenes() -> Path:
    """SHARED_SCENES, or skip the calling test saying where to put the scenes."""
    if not SHARED_SCENES.is_dir():
        pytest.skip(SHARED_SCENES_MISSING)
    return SHARED_SCENES


def load_mcguire_cornell(shared_scenes: Path):
    """A freshly loaded McGuire Cornell box (the caller may change it) seen through
    MCGUIRE_CAMERA."""
    from clrestir.scene import load_scene
    from clrestir.scene.model import Camera

    sc = load_scene(shared_scenes / MCGUIRE_CORNELL)
    sc.camera = Camera(**MCGUIRE_CAMERA)
    return sc


@pytest.fixture(scope="session")
def device():
    from clrestir.device import get_device

    return get_device()


@pytest.fixture(scope="session")
def shared_scenes():
    return require_shared_scenes()


def _optional(importer: str):
    """The module ``clrestir.optional.<importer>()`` returns, or a skip with its reason
    (which names the fix)."""
    from clrestir import optional

    try:
        return getattr(optional, importer)()
    except optional.Unavailable as e:
        pytest.skip(str(e))


@pytest.fixture(scope="session")
def mitsuba():
    """The ``mitsuba`` module with a working variant set (llvm_ad_rgb, else scalar_rgb:
    ``mitsuba.variant()`` says which), or a skip naming the fix."""
    return _optional("import_mitsuba")


@pytest.fixture(scope="session")
def oidn():
    """The ``pyoidn`` module once a child process denoised with it, or a skip naming the fix."""
    return _optional("import_oidn")


@pytest.fixture(scope="session")
def embree():
    """The ``embreex`` module once a child process traced rays with it, or a skip naming the fix."""
    return _optional("import_embree")


@pytest.fixture(scope="module")
def lambert_bsdf(device):
    """tests/kernels/sampling_bsdf.cl built with the Lambert BSDF only (probes.Bsdf)."""
    from probes import Bsdf

    return Bsdf(device, ggx=False)


@pytest.fixture(scope="module")
def ggx_bsdf(device):
    """tests/kernels/sampling_bsdf.cl built with the metallic-roughness (GGX) BSDF only."""
    from probes import Bsdf

    return Bsdf(device, ggx=True)
