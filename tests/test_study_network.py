"""Issue 28, studies over networks: the ``network`` axis, and a network point is its campaign's map.

A network's blocks come from sites of different SEFD, so their noise differs: the campaign
stack weights each block by 1/σ_b² (mission.campaign.stacking). The study keeps one σ per
point (the first site's) and folds every block with its relative weight (SEFD₀/SEFD_b)²
(mission.study.forward.block_weights); the check is the campaign itself — blocks simulated
with their own noise, stacked and inverted by the campaign pipeline — for the same spec and seed.
"""
import numpy as np
import pytest

from mission.study import StudySpec, answer_lines, example_study, plan_study, solve_point

SIDEREAL_S = 23.9344696 * 3600


def network_study(**axes) -> StudySpec:
    base = example_study("ground").base.model_dump(mode="json")
    base["observation"].update(channels=24, time_step=SIDEREAL_S / 48, nights=1)
    base["inversion"]["lmax"] = 4
    return StudySpec.model_validate({"name": "nets", "base": base, "replicates": 1, "axes": axes})


def test_network_axis_sets_observer_network_and_validates():
    s = network_study(network=[["SKA1-Mid"], ["SKA1-Mid", {"telescope": "GBT", "min_elevation": 20}]])
    one, two = s.point_spec((0, 0)), s.point_spec((1, 0))
    assert one.observer.telescope is None and [x.telescope for x in one.observer.sites()] == ["SKA1-Mid"]
    assert [x.telescope for x in two.observer.sites()] == ["SKA1-Mid", "GBT"]
    assert two.observer.network[1].min_elevation == 20
    assert s.labels((1, 0))["network"] == "SKA1-Mid+GBT"
    with pytest.raises(ValueError, match="sweep either 'telescope' or 'network'"):
        network_study(network=[["GBT"]], telescope=["FAST"])
    with pytest.raises(ValueError, match=r"axes\.network\.0"):
        network_study(network=[["SKA1-Mid", "No Such Dish"]])


@pytest.mark.slow
def test_a_network_point_is_its_campaigns_map(tmp_path):
    """SKA1-Mid (1.7 Jy) + GBT (10 Jy): the study point's map equals the campaign's own map."""
    import xarray as xr
    from distributed import Client, LocalCluster

    from mission.campaign.blocks import run_blocks
    from mission.campaign.mapping import invert_to_store
    from mission.campaign.planner import plan_campaign
    from mission.campaign.stacking import stack_store
    from mission.study.run import compute_forward
    from workers.map_product import alm_from_dataset

    s = network_study(network=[["SKA1-Mid", "GBT"]], eirp_per_person=["3000 W"])
    spec = s.point_spec((0, 0, 0))
    cplan = plan_campaign(spec)
    sefd = sorted({round(site.sefd_jy, 3) for site in cplan.sites})
    assert sefd == [1.7, 10.0] and len({b.site for b in cplan.blocks}) == 2
    sig = {b.site: b.noise_sigma for b in cplan.blocks}
    assert sig[1] / sig[0] == pytest.approx(10.0 / 1.7, rel=1e-9)  # the campaign's own per-site noise
    out = str(tmp_path / "campaign.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_blocks(cplan, out, client)
        stack_store(cplan, out, client)
    invert_to_store(cplan, out, plot=False)
    with xr.open_zarr(out, group="map", consolidated=False) as m:
        own = alm_from_dataset(m.load())
    splan = plan_study(s)
    (p,) = splan.points
    assert p.sigma == pytest.approx(sig[0], rel=1e-9)
    fp = compute_forward(splan, p.forward_key)
    np.testing.assert_allclose(sorted(set(fp.blocks["weight"])), [(1.7 / 10.0) ** 2, 1.0], rtol=1e-9)
    got = solve_point(fp, p.sigma, spec.seed)[0]
    np.testing.assert_allclose(got.alm, own, atol=1e-3 * np.abs(own).max())


def test_answer_says_which_network_reaches_the_threshold():
    """The ``reaching`` summary from a hand-made answer: fewest nights, then the lowest EIRP."""
    def row(eirp, value, bound, q):
        return {"eirp": eirp, "requirement": {"value": value, "bound": bound, "hi": {"quality": q}, "text": ""}}

    from mission.study.answer import reaching

    g = {"labels": {"network": "A+B"}, "ceiling": 0.97,
         "min_nights": [row(300.0, None, "more_than", None), row(3000.0, 2.0, "interpolated", 0.93),
                        row(30000.0, 1.0, "at_most", 0.95)]}
    r = reaching(g)
    assert r["reached"] and r["nights"] == 1.0 and r["eirp"] == 30000.0 and r["nights_bound"] == "at_most"
    g2 = {"labels": {"network": "A"}, "ceiling": 0.65, "min_nights": [row(300.0, None, "above_ceiling", None)]}
    assert not reaching(g2)["reached"]
    ans = {"study": "x", "metric": "full_map_correlation", "threshold": 0.9, "replicates": 1, "lmax": 4,
           "observer": "ground", "nights_unit": "1", "eirp_unit": "W", "eirp_axis": "eirp_per_person",
           "groups": [], "reaching": [r, reaching(g2)]}
    text = "\n".join(answer_lines(ans))
    assert "yes  network=A+B: ≤ 1 at 3e+04 W (q=0.950)" in text
    assert "no   network=A: not on this grid (noise-free ceiling 0.650)" in text
