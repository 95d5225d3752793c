"""Sweep on Dask: a two-worker LocalCluster (``workers=2``) and a scheduler address
give the same images and errors as the serial run for the same seeds."""

import os

import numpy as np
import pytest

pytest.importorskip("distributed")

from clrestir import sweep  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402

GRID = {"spatial_neighbors": [0, 3], "initial_light_candidates": [2, 8]}
KW = dict(frames=3, seeds=2, resolution=(24, 24), base=RenderSettings(mutations=0), reference_spp=64,
          progress=False)


@pytest.fixture(scope="module")
def serial(tmp_path_factory, oidn):
    cache = tmp_path_factory.mktemp("cache")
    return cache, sweep.run_sweep("cornell-many-lights", GRID, cache_dir=cache, **KW)


def _same(a_rows, b_rows):
    assert len(a_rows) == len(b_rows) == 4
    for a, b in zip(a_rows, b_rows):
        assert a["label"] == b["label"]
        assert len(a["images"]) == len(b["images"]) == 2
        for x, y in zip(a["images"], b["images"]):
            assert np.array_equal(x, y), f"{a['label']}: worker image differs from the serial one"
        for k in ("mse", "relmse", "flip", "relmse_denoised", "corr"):
            assert a[k] == b[k], k
    # The seeds really differ (otherwise equality above would be trivial).
    assert not np.array_equal(a_rows[0]["images"][0], a_rows[0]["images"][1])


def test_dask_local_cluster_matches_serial(serial, tmp_path):
    cache, rows = serial
    dist = sweep.run_sweep("cornell-many-lights", GRID, cache_dir=cache, workers=2, out_dir=tmp_path, **KW)
    _same(rows, dist)
    assert dist[0]["workers"] >= 1
    assert (tmp_path / "results.csv").is_file()


def test_dask_scheduler_address_matches_serial(serial, tmp_path):
    from distributed import LocalCluster

    cache, rows = serial
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        # A fresh cache: the reference itself is computed as a task on a worker.
        dist = sweep.run_sweep("cornell-many-lights", GRID, cache_dir=tmp_path, scheduler=cluster.scheduler_address,
                               **KW)
        from distributed import Client

        with Client(cluster) as c:
            pids = set(c.run(os.getpid).values())
    assert len(list(tmp_path.glob("*.exr"))) == 1
    _same(rows, dist)
    assert os.getpid() not in pids and len(pids) == 2
