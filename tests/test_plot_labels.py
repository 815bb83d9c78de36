"""Issue 27 item 6: unobserved pixels masked (not zero), labels laid out without overlaps.

As in test_plot_conventions, the figures are caught at ``Figure.savefig`` and their artists
inspected (image arrays and masks, colour maps, tick labels and their bounding boxes,
marker positions), not their pixels.
"""
import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner
from matplotlib.colors import to_rgba

from mission.cli import main


def _visible_labels(labels):
    return [t for t in labels if t.get_visible() and t.get_text()]


def _no_overlap(texts, renderer=None):
    boxes = [t.get_window_extent(renderer) for t in texts]
    for (a, ta), (b, tb) in itertools.combinations(zip(boxes, texts), 2):
        assert not a.overlaps(b), (ta.get_text(), tb.get_text())


def _spectrogram(power):
    n_t, n_f = power.shape
    return xr.Dataset({"power": (("time", "frequency"), power, {"units": "population"})},
                      coords={"time": np.arange(n_t) * 600.0, "frequency": np.linspace(-2e-6, 2e-6, n_f)})


def test_unobserved_stack_pixels_are_masked_grey_and_explained(figures, tmp_path):
    from workers.plots.spectrogram import UNOBSERVED_COLOR, plot_spectrogram

    rng = np.random.default_rng(0)
    p = rng.normal(0, 1e3, (144, 80))
    p[:, 70] = 0.0  # a measured zero is data
    p[60:100] = np.nan  # a ground stack's hours below the horizon: empty phase bins
    observed = np.ones(p.shape, bool)
    observed[:, :5] = False  # a strip of rest channels no observed band reached
    for norm in ("asinh", "log"):
        plot_spectrogram(_spectrogram(p), tmp_path / f"{norm}.png", norm=norm, observed=observed)
    for fig in figures:
        im = fig.axes[0].get_images()[0]
        arr = im.get_array()
        assert np.ma.isMaskedArray(arr)
        mask = np.ma.getmaskarray(arr)
        assert mask[60:100].all() and mask[:, :5].all()  # nothing observed: masked
        assert not mask[:60, 5:].any() and not mask[100:, 5:].any()  # observed, zero power included
        bad = im.get_cmap().get_bad()
        assert tuple(bad) == to_rgba(UNOBSERVED_COLOR)
        assert tuple(bad) != tuple(im.get_cmap()(0.0)) and tuple(bad) != tuple(im.get_cmap()(im.norm(0.0)))
        legend = fig.axes[0].get_legend()
        assert legend is not None and [t.get_text() for t in legend.get_texts()] == ["not observed"]


def test_stack_mask_follows_coverage_and_the_observed_band():
    from mission.campaign.plots import stack_observed
    from workers.grids import FrequencyGrid

    rest = FrequencyGrid.symmetric(2e-6, 40)
    n_phase = 12
    phase = (np.arange(n_phase) + 0.5) * 2 * np.pi / n_phase
    # one block whose observed band starts 3.5 channels above the rest band's, with the Doppler
    # factor that, corrected, maps it back onto the rest band: (1 + β) e₀ + β = e₀ + shift
    shift = 3.5 * rest.step
    block = SimpleNamespace(beta=np.full(n_phase, shift / (1 + rest.edges[0])), freq_start=rest.edges[0] + shift,
                            fold_phase=phase)
    plan = SimpleNamespace(blocks=[block], rest=rest, n_chan=rest.n)
    coverage = np.ones(n_phase)
    coverage[4:7] = 0
    raw = stack_observed(plan, n_phase, coverage, corrected=False)
    assert not raw[4:7].any()  # empty phase bins
    assert not raw[:, :3].any() and raw[[0, 1, 2, 3, 7, 8, 9, 10, 11], 3:].all()  # the uncorrected strip
    fixed = stack_observed(plan, n_phase, coverage, corrected=True)
    assert fixed[0].sum() >= rest.n - 1  # corrected, the band covers the rest grid (to an edge channel)


def test_asinh_colorbar_labels_do_not_crowd(figures, tmp_path):
    from workers.plots.spectrogram import plot_spectrogram

    rng = np.random.default_rng(1)
    p = rng.normal(0, 1e3, (100, 60))
    p[40:45, 20:25] = 3e7  # bright signal over noise: asinh linear within ±σ, log above
    plot_spectrogram(_spectrogram(p), tmp_path / "a.png", norm="asinh", noise_sigma=1e3)
    cax = figures[0].axes[1]
    labels = _visible_labels(cax.get_yticklabels())
    assert len(labels) >= 3
    _no_overlap(labels)
    assert cax.yaxis.get_offset_text().get_text() == ""
    assert all("e+" not in t.get_text() for t in labels)


def test_sigma_panel_has_no_offset_text_under_its_title(figures, tmp_path):
    from workers.plots.maps import plot_map

    lat, lon = np.linspace(-90, 90, 19), np.arange(36) * 10.0 - 175
    v = np.outer(np.cos(np.radians(lat)), np.ones(36)) * 3e8
    plot_map(lat, lon, v, tmp_path / "m.png", title="earth-from-the-moon: recovered map, l ≤ 10",
             units="population sr-1", sigma=1.5e8 + 0.1 * v)
    fig = figures[0]
    cbars = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert len(cbars) == 2
    for cax in cbars:
        assert cax.yaxis.get_offset_text().get_text() == ""
        assert "10⁸" in cax.get_ylabel()
    sigma_ax = [a for a in fig.axes if a.get_title().startswith("uncertainty")][0]
    title = sigma_ax.title.get_window_extent()
    for cax in cbars:
        for t in _visible_labels(cax.get_yticklabels()) + [cax.yaxis.label]:
            assert not title.overlaps(t.get_window_extent()), t.get_text()


def _requirement(bound, value):
    p = {"x": value, "quality": 0.95, "std": 0.01}
    return {"bound": bound, "value": value if bound == "interpolated" else None,
            "lo": p if bound == "more_than" else None, "hi": p if bound == "at_most" else None}


def test_requirement_markers_do_not_overlap_and_nights_are_labelled_1_3_9(figures, tmp_path):
    from mission.study.plots import plot_requirements

    eirps = [100.0, 300.0, 1000.0]
    groups = [{"labels": {"telescope": t, "sefd": f"{s} Jy"},
               "min_nights": [{"eirp": e, "requirement": _requirement(b, v)}
                              for e, (b, v) in zip(eirps, (("more_than", 9.0), ("interpolated", 3.0),
                                                           ("at_most", 1.0)))]}
              for t, s in (("SKA1-Mid", 1.7), ("MeerKAT", 2.0), ("GBT", 10.0))]  # equal requirements
    ans = {"groups": groups, "study": "s", "eirp_axis": "eirp_per_person", "eirp_unit": "W", "nights_unit": "nights",
           "metric": "map_correlation", "threshold": 0.9, "observer": "ground", "nights_values": [1.0, 3.0, 9.0],
           "campaigns_done": 27, "campaigns": 27}
    plot_requirements(ans, tmp_path / "r.png")
    fig = figures[0]
    ax = fig.axes[0]
    assert [t.get_text() for t in _visible_labels(ax.get_yticklabels())] == ["1", "3", "9"]
    assert [t.get_text() for t in _visible_labels(ax.get_xticklabels())] == ["100", "300", "1000"]
    marks = [ln for ln in ax.get_lines() if ln.get_marker() not in ("None", None, "") and len(ln.get_xdata()) == 1]
    assert len(marks) == 9
    px = fig.dpi / 72.0
    centres = [ln.get_transform().transform((ln.get_xdata()[0], ln.get_ydata()[0])) for ln in marks]
    for (a, la), (b, lb) in itertools.combinations(zip(centres, marks), 2):
        size = (la.get_markersize() + lb.get_markersize()) / 2 * px
        assert np.max(np.abs(a - b)) >= size, (la.get_xdata(), lb.get_xdata())  # marker boxes apart


def test_quality_log_axis_is_labelled_with_the_night_counts(figures, tmp_path):
    from mission.study import StudySpec, example_study, plan_study, study_dataset
    from mission.study.plots import plot_quality_vs_nights

    base = example_study().base.model_dump(mode="json")
    s = StudySpec.model_validate({"name": "n", "base": base, "replicates": 1, "outputs": {},
                                  "axes": {"telescope": ["SKA1-Mid", "GBT"], "nights": [1, 3, 9]}})
    ds = study_dataset(plan_study(s))
    ds["done"].values[...] = 1
    ds["map_correlation_mean"].values[...] = [[0.5, 0.8, 0.95], [0.3, 0.6, 0.85]]
    plot_quality_vs_nights(ds, tmp_path / "q.png", "map_correlation", 0.9)
    ax = figures[0].axes[0]
    assert ax.get_xscale() == "log"
    assert [t.get_text() for t in _visible_labels(ax.get_xticklabels())] == ["1", "3", "9"]
    _no_overlap(_visible_labels(ax.get_xticklabels()))


def test_moon_periodogram_says_the_peak_is_the_apparent_period(figures, tmp_path):
    from mission.infer import plot_inference
    from mission.infer.report import PERIODOGRAM_FLOOR_SIGMA

    grid = np.linspace(20, 30, 400) * 3600.0
    stat = 30 * np.exp(-((grid / 3600 - 24.84) / 0.1) ** 2) - 20 * np.exp(-((grid / 3600 - 22) / 0.5) ** 2)
    pg = SimpleNamespace(period_grid=grid, statistic=stat, period=24.84 * 3600, n_harmonics=4)
    c = SimpleNamespace(x=np.linspace(24.8, 24.9, 5) * 3600, log_evidence=-np.arange(5.0), kind="profile")
    e = SimpleNamespace(value=24.84 * 3600, interval68=(24.83 * 3600, 24.85 * 3600), interval95=(24.82 * 3600, 24.86 * 3600))
    result = SimpleNamespace(periodogram=pg, curves={"rotation_period": c}, estimates={"rotation_period": e})
    plot_inference(result, tmp_path / "x", truth={"rotation_period": 23.9345}, observer="moon")
    ax = figures[0].axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert any(s.startswith("P = 24.84 h") and "apparent" in s for s in labels), labels
    assert any(s.startswith("truth 23.934") and "sidereal" in s for s in labels), labels
    expected = [ln for ln in ax.get_lines() if ln.get_label().startswith("expected apparent")]
    assert len(expected) == 1 and float(expected[0].get_xdata()[0]) == pytest.approx(24.84, abs=0.01)
    assert ax.get_ylim()[0] == pytest.approx(PERIODOGRAM_FLOOR_SIGMA)  # not down to -20
    # a distant observer's periodogram keeps the plain labels
    plot_inference(result, tmp_path / "y", truth={"rotation_period": 23.9345})
    labels = [ln.get_label() for ln in figures[2].axes[0].get_lines()]
    assert not any("apparent" in s or "sidereal" in s for s in labels)


def test_moon_plan_explains_why_theta_differs_from_the_paper():
    r = CliRunner().invoke(main, ["campaign", "plan", "moon"])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    i = max(k for k, x in enumerate(lines) if "(paper 23.40)" in x)
    note = lines[i + 1]
    assert "obliquity" in note and "orbit normal" in note and "18.6 yr" in note
    theta = float(lines[i].split("theta ")[1].split(" deg")[0])
    assert 18.2 <= theta <= 28.8  # 23.44 ± 5.15 deg (± the osculating wobble): the range the note gives
    assert math.isclose(theta, 27.69, abs_tol=0.05)  # at the example's epoch (2027-01)


@pytest.mark.parametrize("values", [[1, 3, 9], [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 16, 20, 30],
                                    list(np.geomspace(10, 1e5, 13)), [100, 300, 1000, 3000, 1e4, 3e4]])
def test_grid_axis_labels_never_overlap(values):
    from matplotlib.figure import Figure

    from mission.study.plots import MAX_TICK_LABELS, _grid_ticks

    fig = Figure(figsize=(4.2, 3.2), dpi=110)
    ax = fig.subplots()
    _grid_ticks(ax, "x", values, log=True)
    fig.canvas.draw()
    labels = _visible_labels(ax.get_xticklabels())
    assert 2 <= len(labels) <= MAX_TICK_LABELS and labels[0].get_text() == f"{values[0]:g}"
    assert len(ax.get_xticks()) == len(values)  # every grid value ticked
    _no_overlap(labels)
    assert all("e+" not in t.get_text() and "$" not in t.get_text() for t in labels)
