"""Fleets on a distributed engine: the Dask recipe of docs/performance.md ("Fleets"), run on a
``dask.distributed.LocalCluster``, gives what ``calib identify --data FOLDER --jobs 2`` gives.

Skipped when dask is absent (``pip install -e ".[dask]"``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import calib
from calib.cli.entry import main

dask = pytest.importorskip("dask", reason="dask is not installed (pip install -e \".[dask]\")")
distributed = pytest.importorskip("dask.distributed", reason="dask.distributed is not installed")


def test_dask_recipe_matches_jobs(tmp_path, capsys):
    camps = tmp_path / "campaigns"
    camps.mkdir()
    ur5 = calib.load_robot(robot="ur5")
    for s in (1, 2):
        calib.save_measurements(camps / f"arm{s}.npz", calib.simulate(ur5, 30, noise=2e-5, seed=s))
    assert main(["identify", "--robot", "ur5", "--tool", "tool0", "--data", str(camps), "--out",
                 str(tmp_path / "pool"), "--jobs", "2", "--model", "auto"]) == 0
    capsys.readouterr()

    # the recipe of docs/performance.md, as written there, on a local cluster of two processes
    from calib.cli.fleet import identify_campaign

    files = sorted(camps.glob("*.npz"))
    (tmp_path / "results").mkdir()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  env={"OPENBLAS_NUM_THREADS": "1"}) as cluster, distributed.Client(cluster):
        rows = dask.compute(*[dask.delayed(identify_campaign)({"robot": "ur5", "tool": "tool0"}, f,
                                                              f"{tmp_path}/results/{f.stem}", {"model": "auto"})
                              for f in files])
    assert [r.status for r in rows] == ["ok", "ok"], rows
    for f, row in zip(files, rows, strict=True):
        a = json.loads((tmp_path / "results" / f.stem / "result.json").read_text())
        b = json.loads((tmp_path / "pool" / f.stem / "result.json").read_text())
        np.testing.assert_allclose([p["value"] for p in a["parameters"]], [p["value"] for p in b["parameters"]],
                                   rtol=0, atol=1e-12)
        assert row.rms_after == b["rms_after"] and row.model == b["model"]
