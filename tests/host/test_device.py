"""Device selection: PoCL CPU by default, the newest of two PoCL platforms, explicit
specs, and clear errors."""

import pytest

from clrestir import device as dev
from clrestir.errors import ClrestirError


class _P:
    def __init__(self, name, version):
        self.name, self.version = name, version


class _D:
    def __init__(self, name, cpu=True):
        import pyopencl as cl

        self.name = name
        self.type = cl.device_type.CPU if cpu else cl.device_type.GPU


def test_version_key_orders_pocl_versions():
    old = "OpenCL 3.0 PoCL 3.0-rc2  Linux, Release, RELOC, LLVM 14.0.6"
    new = "OpenCL 3.0 PoCL 6.0+debian  Linux, None+Asserts, RELOC, LLVM 17.0.6"
    assert dev._version_key(new) > dev._version_key(old)
    assert dev._version_key("OpenCL 3.0 PoCL 3.1") > dev._version_key("OpenCL 3.0 PoCL 3.0")


def test_two_pocl_platforms_pick_the_newer(monkeypatch):
    pocl = "Portable Computing Language"
    plats = [_P(pocl, "OpenCL 3.0 PoCL 3.0-rc2"), _P(pocl, "OpenCL 3.0 PoCL 6.0+debian")]
    devs = [(0, 0, plats[0], _D("cpu-a")), (1, 0, plats[1], _D("cpu-b"))]
    monkeypatch.setattr(dev, "_all_devices", lambda: (plats, devs))
    (pi, di, p, d), note = dev._pick(None)
    assert pi == 1 and "6.0" in note
    # order of discovery does not matter
    monkeypatch.setattr(dev, "_all_devices", lambda: (plats[::-1], devs[::-1]))
    (pi, di, p, d), note = dev._pick(None)
    assert p.version.endswith("6.0+debian")


def test_pocl_cpu_preferred_over_other_platforms(monkeypatch):
    plats = [_P("NVIDIA CUDA", "OpenCL 3.0 CUDA"), _P("Portable Computing Language", "OpenCL 3.0 PoCL 3.0")]
    devs = [(0, 0, plats[0], _D("gpu", cpu=False)), (1, 0, plats[1], _D("cpu"))]
    monkeypatch.setattr(dev, "_all_devices", lambda: (plats, devs))
    (pi, _, _, _), _ = dev._pick(None)
    assert pi == 1
    (pi, _, _, _), _ = dev._pick("0:0")
    assert pi == 0
    (pi, _, _, _), _ = dev._pick("gpu")
    assert pi == 0


def test_no_device_error_says_what_was_searched(monkeypatch):
    monkeypatch.setattr(dev, "_all_devices", lambda: ([], []))
    with pytest.raises(ClrestirError) as err:
        dev._pick(None)
    assert "pip install" in str(err.value) and "searched" in str(err.value)


def test_bad_spec_is_a_clear_error():
    with pytest.raises(ClrestirError, match="does not exist"):
        dev.get_device("7:3")
    with pytest.raises(ClrestirError, match="no OpenCL device matches"):
        dev.get_device("no-such-device-name")


def test_pyopencl_ctx_is_honoured(monkeypatch):
    monkeypatch.setenv("PYOPENCL_CTX", "0:0")
    d = dev.get_device()
    assert "0:0" in d.note


def test_info_lists_devices_and_cache():
    lines = dev.info_lines()
    assert lines[0].startswith("kernel cache (POCL_CACHE_DIR)")
    assert any("compute units" in l for l in lines)


def test_default_device_is_pocl_cpu(device):
    assert device.is_pocl
