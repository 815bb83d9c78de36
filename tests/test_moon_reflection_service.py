"""A ``moon_reflection`` campaign through the service (issue 31): a real ``technomap serve``
(uvicorn) on loopback and a real Dask cluster (``dask scheduler`` + two ``dask worker``
processes). Submit over HTTP, poll, download; the receiving leg stored in the job's store is
judged against astropy positions of the Moon and the telescope, differenced in time here."""
from __future__ import annotations

import io

import numpy as np
import pytest

from test_moon_reflection import C, _moon_gcrs
from test_service_support import DaskProcesses, Service, wait_job

pytestmark = [pytest.mark.cluster, pytest.mark.slow, pytest.mark.timeout(900)]


def _receiving_leg(location, mjd, dt=5.0):
    """(d₂ [m], ḋ₂ [m/s]) Moon to telescope at the reflection time t − d₂/c (≈ 1.28 s)."""
    import astropy.units as u
    from astropy.time import Time

    def d2(t):
        return np.linalg.norm(_moon_gcrs(t) - location.get_gcrs(t).cartesian.xyz.to_value(u.m).T, axis=1)

    t = Time(mjd, format="mjd", scale="utc")
    t = t - (d2(t) / C) * u.s
    return d2(t), (d2(t + dt * u.s) - d2(t - dt * u.s)) / (2 * dt)


def test_moon_reflection_job_over_http_matches_astropy(tmp_path):
    import xarray as xr
    from astropy.coordinates import EarthLocation
    import astropy.units as u

    from mission.campaign.spec import example_spec

    spec = example_spec("moon_reflection").model_dump(mode="json")
    spec["observation"]["nights"] = 1  # one Moon pass at FAST
    spec["inversion"]["lmax"] = 6
    cluster = DaskProcesses(tmp_path / "dask").start()
    service = Service(tmp_path / "data", cluster.address).start()
    try:
        with service.http() as http:
            r = http.post("/campaigns", json=spec)
            assert r.status_code == 201, r.text
            job = wait_job(http, r.json()["id"], timeout=780)
            assert job["state"] == "done", job
            products = {p["name"]: p for p in http.get(f"/jobs/{job['id']}/products").json()}
            assert {"stack.nc", "map.nc"} <= set(products), sorted(products)
            nc = xr.open_dataset(io.BytesIO(http.get(products["map.nc"]["url"]).content), engine="h5netcdf")
            assert "intensity" in nc
    finally:
        service.stop()
        cluster.stop()
    ds = xr.open_zarr(str(service.data / "jobs" / job["id"] / "campaign.zarr"), consolidated=False)
    assert ds["v_receiver"].attrs["units"] == "m/s" and ds["moon_distance_rx"].attrs["units"] == "m"
    # FAST (Nan et al. 2011): 25.6529 N, 106.8566 E, 1110 m, typed here, not read from our catalogue
    fast = EarthLocation.from_geodetic(106.8566 * u.deg, 25.6529 * u.deg, 1110 * u.m)
    n = int(ds["n_valid"].values[0])
    mjd = ds["mjd"].values[0, :n]
    d2, v2 = _receiving_leg(fast, mjd)
    assert np.all(ds["moon_elevation"].values[0, :n] > 0)
    np.testing.assert_allclose(ds["moon_distance_rx"].values[0, :n], d2, atol=3e3)  # 3 km of 3.8e5 km
    np.testing.assert_allclose(ds["v_receiver"].values[0, :n], v2, atol=1.0)  # m/s; the leg spans ±400 m/s
    assert np.ptp(v2) > 100  # the check spans a real range of the drift it corrects
