"""Every netCDF download is CF-1.10 as the IOOS compliance-checker judges it (issue 27 item 1).

Outside truth: ``compliance-checker`` (PyPI, in the dev extra; its UDUNITS comes inside the
cf-units wheel) runs its ``cf:1.10`` suite on ``map.nc``, ``stack.nc`` and
``stack_uncorrected.nc`` as the service serves them (``group_netcdf``), for a distant
campaign run by the service's job queue, a ground and a Moon campaign, and on a trade
study's store written by the same netCDF writer (studies have no download of their own).
Every error (high priority) and warning (medium priority) fails, with the checker's messages.
The service case runs by default (~50 s: the job writes its plots too); ground, Moon and the
study are ``slow`` (~20-40 s each), which CI runs as well.

Offline: the checker's standard-name table is the one packaged with it
(``compliance_checker/data/cf-standard-name-table.xml``, named by ``CF_STANDARD_NAME_TABLE``);
its download function is replaced by one that fails the test, so no run reaches the network.
"""
from __future__ import annotations

import re
import threading
from importlib.resources import files

import pytest
import xarray as xr
import yaml

import compliance_checker.cf.util as cc_util  # the dev extra has it; CI fails rather than skips without it
from compliance_checker.suite import CheckSuite

CHECK = "cf:1.10"
GROUPS = ("map", "stack", "stack_uncorrected")


def _small(observer: str) -> dict:
    """The smallest campaign the product tests run (2 nights, 40 channels, lmax 3, big cities)."""
    from mission.campaign.spec import dump_spec, example_spec

    spec = yaml.safe_load(dump_spec(example_spec(observer), "yaml"))
    spec["observation"].update(nights=2, channels=40, time_step="1436.068176 s")
    spec["inversion"]["lmax"] = 3
    spec["transmitters"]["min_population"] = 2000000
    return spec


@pytest.fixture(scope="module")
def offline_checker():
    """A CheckSuite with the packaged standard-name table; a download attempt fails the test."""
    mp = pytest.MonkeyPatch()
    table = files("compliance_checker") / "data/cf-standard-name-table.xml"
    assert table.is_file(), "compliance-checker ships no standard-name table"
    mp.setenv("CF_STANDARD_NAME_TABLE", str(table))
    attempts = []
    mp.setattr(cc_util, "download_cf_standard_name_table", lambda *a, **k: attempts.append(a) or 1 / 0)
    suite = CheckSuite()
    suite.load_all_available_checkers()
    assert CHECK in suite.checkers, sorted(suite.checkers)
    yield suite
    mp.undo()
    assert not attempts, f"compliance-checker tried to download a standard-name table: {attempts}"


def findings(suite: CheckSuite, path) -> dict[str, list[str]]:
    """The checker's errors (high priority), warnings (medium) and suggestions (low) for ``path``."""
    ds = suite.load_dataset(str(path))
    try:
        groups, crashed = suite.run_all(ds, [CHECK], skip_checks=[])[CHECK]
    finally:
        ds.close()
    out = {"errors": [f"check crashed: {k}: {v}" for k, v in crashed.items()], "warnings": [], "suggestions": []}
    kind = {3: "errors", 2: "warnings", 1: "suggestions"}
    for res in groups:  # the checker's own rule (CheckSuite.reasoning_routine): an issue scores below its maximum
        if res.value[0] != res.value[1]:
            out[kind.get(res.weight, "errors")] += [f"{res.name}: {m}" for m in res.msgs] or [f"{res.name}: {res.value}"]
    return out


def assert_clean(suite, path):
    f = findings(suite, path)
    problems = f["errors"] + f["warnings"]
    assert not problems, (f"{path.name}: compliance-checker {CHECK}: {len(f['errors'])} errors, "
                          f"{len(f['warnings'])} warnings:\n  " + "\n  ".join(problems))


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as c:
        yield c


@pytest.fixture(scope="module")
def service_job(client, tmp_path_factory):
    """A distant campaign run as the service runs a job (its queue's ``_run``, in-process)."""
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import parse_spec
    from mission.service.jobs import JobStore
    from mission.service.queue import JobQueue, TrackingClient, job_store_path
    from mission.service.settings import Settings

    root = tmp_path_factory.mktemp("svc")
    spec = _small("distant")
    plan = plan_campaign(parse_spec(spec))
    store = JobStore(root / "jobs.sqlite")
    q = JobQueue(store, root, client, Settings(data=root))
    jid = "cf" * 16
    job_store_path(root, jid).parent.mkdir(parents=True)
    store.add(jid, spec["name"], spec, plan.spec_hash, 1, plan.n_blocks)
    job = store.claim()  # the run's claim: every write of a running job carries it (fencing)
    assert job is not None and job.id == jid
    q._run(job, threading.Event(), TrackingClient(client))
    assert store.get(jid).state == "done", store.get(jid)
    return root, jid, job_store_path(root, jid)


def _downloads(store, dest):
    from mission.service.app import group_netcdf

    return {g: group_netcdf(store, g, dest / f"{g}.nc") for g in GROUPS if (store / g / "zarr.json").is_file()}


def _campaign(client, observer, tmp_path_factory):
    """``campaign run`` of the small ``observer`` campaign (the CLI's own steps, in-process)."""
    from mission.campaign.pipeline import run_campaign
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import parse_spec
    from workers.cf import running_command

    d = tmp_path_factory.mktemp(observer)
    store = d / "campaign.zarr"
    with running_command(["technomap", "campaign", "run", f"{observer}.yaml", "--out", str(store), "--no-plots"]):
        run_campaign(plan_campaign(parse_spec(_small(observer))), str(store), client, plots=False)
    return _downloads(store, d)


def test_service_downloads_pass_and_name_the_job(offline_checker, service_job):
    root, jid, store = service_job
    files_ = _downloads(store, root / "downloads")
    assert set(files_) == set(GROUPS)
    for path in files_.values():
        assert_clean(offline_checker, path)
    stack = xr.open_dataset(files_["stack"], engine="h5netcdf")
    m = xr.open_dataset(files_["map"], engine="h5netcdf")
    for nc in (stack, m):  # the job's equivalent command and id, not the server's command line
        assert f"service job {jid}" in nc.attrs["history"] and "technomap campaign run" in nc.attrs["history"]
        assert "serve" not in nc.attrs["history"].replace("service", "")
    assert "phase-folded stack" in stack.attrs["title"] and not re.search(r"\bmaps?\b", stack.attrs["title"])
    assert re.search(r"\bmap\b", m.attrs["title"])
    for var, cf, tm in (("folded_power", "1", "population"), ("weight", "1", "1 / population2")):
        assert (stack[var].attrs["units"], stack[var].attrs["technomap_units"]) == (cf, tm)
    assert m["intensity"].attrs["units"] == "sr-1" and m["intensity"].attrs["technomap_units"] == "population / sr"
    for c in ("frequency", "phase"):
        assert "_FillValue" not in stack[c].encoding
    import h5py

    with h5py.File(files_["map"]) as fh:  # below xarray: the file itself has no fill on coordinates
        assert not [c for c in ("lat", "lon", "frequency") if "_FillValue" in fh[c].attrs]


@pytest.mark.slow
def test_study_store_as_netcdf_passes_and_round_trips(offline_checker, client, tmp_path):
    """A trade study (string ``telescope``/``target`` axes, metrics per steradian, Jy, pc)
    through the downloads' writer: clean, and decoded back to the store's values and units."""
    from click.testing import CliRunner

    from mission.cli import main
    from mission.study import StudySpec, run_study
    from workers.netcdf import decode_complex, write_netcdf4

    study = yaml.safe_load(CliRunner().invoke(main, ["study", "example"]).output)  # as test_product_conventions
    study["base"]["observation"].update(channels=40, time_step="1436.068176 s")
    study["base"]["inversion"]["lmax"] = 3
    study["base"]["transmitters"]["min_population"] = 2000000
    study.update(axes={"target": ["Ross 128 b", "YZ Ceti b"], "telescope": ["SKA1-Mid", "GBT"], "nights": [1]},
                 replicates=1, outputs={"maps": True, "map_lat": 8})
    run_study(StudySpec.model_validate(study), str(tmp_path / "study.zarr"), client)
    ds = xr.open_zarr(tmp_path / "study.zarr", consolidated=False).load()
    path = write_netcdf4(ds, tmp_path / "study.nc")
    assert_clean(offline_checker, tmp_path / "study.nc")
    nc = xr.open_dataset(path, engine="h5netcdf")
    assert nc["telescope_label"].dims == ("telescope",) and "telescope" not in nc.variables  # CF 6.1 labels
    assert (nc["sefd"].attrs["units"], nc["target_distance"].attrs["units"]) == ("1e-26 W m-2 Hz-1", "parsec")
    back = decode_complex(nc.load())
    xr.testing.assert_equal(back, ds)
    for name in ds.variables:
        assert back[name].attrs == ds[name].attrs, name


@pytest.mark.slow
def test_ground_downloads_pass(offline_checker, client, tmp_path_factory):
    for path in _campaign(client, "ground", tmp_path_factory).values():
        assert_clean(offline_checker, path)


@pytest.mark.slow
def test_moon_downloads_pass(offline_checker, client, tmp_path_factory):
    files_ = _campaign(client, "moon", tmp_path_factory)
    assert {"map", "stack"} <= set(files_)
    for path in files_.values():
        assert_clean(offline_checker, path)


def test_checker_sees_what_the_issue_measured(offline_checker, tmp_path):
    """The check is not vacuous: the pre-fix spellings (population units, a _FillValue on a
    coordinate) written straight through xarray are errors to it."""
    import numpy as np

    ds = xr.Dataset({"folded_power": (("phase",), np.ones(4), {"units": "population", "long_name": "p"})},
                    coords={"phase": ("phase", np.arange(4.0), {"units": "rad", "long_name": "phase"})},
                    attrs={"Conventions": "CF-1.10", "title": "t", "history": "h"})
    ds.to_netcdf(tmp_path / "old.nc", engine="h5netcdf")
    errors = " ".join(findings(offline_checker, tmp_path / "old.nc")["errors"])
    assert "population" in errors and "UDUNITS" in errors and "_FillValue" in errors
