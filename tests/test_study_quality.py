"""Issue 28, the honest study quality: the default answer counts the longitudes a site never sees.

A single ground site (SKA1-Mid on Ross 128 b, one night: a 9.6-h window of an Earth twin
turning once a sidereal day) leaves most of the planet's power in modes its coverage cannot
constrain. The correlation over the constrained modes ignores them and passes 0.9; the
full-map correlation (every mode 1 ≤ l ≤ lmax, against the catalogue truth) does not. The
answer must say which quality it used, in the text, the JSON and the store's attributes.
"""
import json

import numpy as np
import pytest
from click.testing import CliRunner

from mission.cli import main
from mission.study import StudySpec, answer, answer_lines, example_study, open_study, run_study

#: a ground plan and a study run on an in-process cluster: ~1 min on a quiet machine
pytestmark = pytest.mark.slow

SIDEREAL_S = 23.9344696 * 3600
THRESHOLD = 0.9


def one_site_study() -> StudySpec:
    base = example_study("ground").base.model_dump(mode="json")
    base["observation"].update(channels=24, time_step=SIDEREAL_S / 48, nights=1)
    base["inversion"]["lmax"] = 4
    return StudySpec.model_validate({"name": "one-site", "base": base, "replicates": 1,
                                     "axes": {"eirp_per_person": ["1000 W", "100000 W"]}})


@pytest.fixture(scope="module")
def one_site(tmp_path_factory):
    from distributed import Client, LocalCluster

    store = str(tmp_path_factory.mktemp("quality") / "one-site.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_study(one_site_study(), store, client)
    return store


def test_one_site_scores_lower_on_the_full_map_at_every_point(one_site):
    """Every point (and the noise-free ceiling) of the one-site study: the full-map correlation
    is below the constrained one, and only the constrained ceiling reaches the threshold. (That
    each equals a correlation of maps synthesised with scipy's sph_harm_y is
    tests/test_study.py::test_the_one_map_correlation_equals_a_grid_correlation_made_with_scipy.)"""
    ds = open_study(one_site)
    full, constrained = ds["full_map_correlation"].values.ravel(), ds["map_correlation"].values.ravel()
    assert np.all(np.isfinite(full)) and np.all(np.isfinite(constrained))
    assert np.all(full < constrained)  # unseen longitudes count against the full map only
    ceiling = float(ds["full_map_correlation_ceiling"].values.max())
    assert ceiling < THRESHOLD <= float(ds["map_correlation_ceiling"].values.max())


def test_default_answer_does_not_claim_what_only_the_constrained_quality_reaches(one_site):
    ds = open_study(one_site)
    old = answer(ds, "map_correlation", THRESHOLD, one_site)
    new = answer(ds, threshold=THRESHOLD, store=one_site)
    old_bounds = [r["requirement"]["bound"] for g in old["groups"] for r in g["min_eirp"]]
    new_bounds = [r["requirement"]["bound"] for g in new["groups"] for r in g["min_eirp"]]
    assert set(old_bounds) <= {"at_most", "interpolated"}, old_bounds  # the constrained quality passes 0.9
    assert set(new_bounds) == {"above_ceiling"}, new_bounds  # the full map never does from one site
    assert new["metric"] == "full_map_correlation" and new["quality"]["name"] == "full"
    assert old["quality"]["name"] == "constrained"
    (g,) = new["groups"]
    assert any("sites spread in longitude" in t for t in g["lift"]), g["lift"]
    assert "quality 'full'" in answer_lines(new)[1]
    assert ds.attrs["default_quality"] == "full_map_correlation"
    assert ds["full_map_correlation"].attrs["quality"] == "full"
    assert ds["map_correlation_mean"].attrs["quality"] == "constrained"


def test_cli_answer_names_its_quality_and_keeps_the_old_one_selectable(one_site):
    r = CliRunner()
    default = r.invoke(main, ["study", "answer", one_site, "--threshold", str(THRESHOLD), "--format", "json"])
    assert default.exit_code == 0, default.output
    doc = json.loads(default.output)
    assert doc["quality"]["name"] == "full" and doc["metric"] == "full_map_correlation"
    old = r.invoke(main, ["study", "answer", one_site, "--threshold", str(THRESHOLD), "--quality", "constrained"])
    assert old.exit_code == 0, old.output
    assert "quality 'constrained'" in old.output and "never (threshold" not in old.output
    text = r.invoke(main, ["study", "answer", one_site, "--threshold", str(THRESHOLD)])
    assert "quality 'full'" in text.output and "never (threshold 0.9 > noise-free ceiling" in text.output
    clash = r.invoke(main, ["study", "answer", one_site, "--quality", "full", "--metric", "map_correlation"])
    assert clash.exit_code != 0 and "--quality full is --metric full_map_correlation" in clash.output
