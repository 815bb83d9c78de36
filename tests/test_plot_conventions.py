"""Plot fixes of issue 17, checked on the figures' artists (colour map, norm, ticks, lines, text),
not only on the existence of a PNG. Every figure is caught at ``Figure.savefig``."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from mission.cli import main


def _images(fig):
    return [im for ax in fig.axes for im in ax.get_images()] + \
           [c for ax in fig.axes for c in ax.collections if hasattr(c, "get_array") and c.get_array() is not None]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("camp")
    spec = yaml.safe_load(CliRunner().invoke(main, ["campaign", "example", "--observer", "distant"]).output)
    spec["observation"].update(nights=3, channels=60, time_step="717.1 s")
    spec["inversion"]["lmax"] = 4
    spec["transmitters"]["min_population"] = 1000000
    (d / "c.yaml").write_text(yaml.safe_dump(spec))
    r = CliRunner().invoke(main, ["campaign", "run", str(d / "c.yaml"), "--out", str(d / "c.zarr"),
                                  "--workers", "1", "--no-plots"])
    assert r.exit_code == 0, r.output
    return d / "c.zarr"


def test_campaign_pngs_use_asinh_and_are_not_mostly_black(campaign, figures):
    from matplotlib.colors import AsinhNorm

    from mission.campaign.plots import write_plots
    from mission.campaign.store import plan_from_store

    plan = plan_from_store(str(campaign))
    lines = write_plots(plan, str(campaign))
    assert len(figures) == 3
    for fig in figures:
        im = fig.axes[0].get_images()[0]
        assert isinstance(im.norm, AsinhNorm)
        data = np.ma.masked_invalid(im.get_array())
        levels = im.norm(data)
        # measured on the distant example: linear scaling put 100% of the stack's pixels in the
        # darkest quarter of the colour map (asinh: 24%)
        assert np.mean(levels < 0.25) < 0.5, np.mean(levels < 0.25)
        title = fig.axes[0].title
        tb = title.get_window_extent()
        assert fig.bbox.x0 <= tb.x0 and tb.x1 <= fig.bbox.x1 and tb.y1 <= fig.bbox.y1  # not clipped
        cbar_label = fig.axes[1].yaxis.label.get_window_extent()
        assert not tb.overlaps(cbar_label)
    # the distant observer has β = 0: the uncorrected stack is identical, and the plots say why
    assert all(not np.any(b.beta) for b in plan.blocks)
    assert "identical" in figures[2].axes[0].title.get_text()
    assert any("same as the stack" in s for s in lines)


def test_signed_comparison_maps_are_diverging_and_centred(figures, tmp_path):
    from workers.plots.maps import plot_map_comparison

    lat, lon = np.linspace(-90, 90, 19), np.arange(36) * 10.0 - 175
    L, G = np.meshgrid(np.radians(lat), np.radians(lon), indexing="ij")
    signed = np.sin(L) * np.cos(G) + 0.3  # mostly one sign: limits asymmetric
    plot_map_comparison(signed, 0.9 * signed, lat, lon, tmp_path / "s.png", units="population / sr")
    plot_map_comparison(np.abs(signed), np.abs(signed), lat, lon, tmp_path / "u.png", units="1")
    s_fig, u_fig = figures
    for c in _images(s_fig)[:2]:
        assert c.get_cmap().name == "RdBu_r"
        assert c.norm(0.0) == pytest.approx(0.5) and c.norm.vmin == pytest.approx(-c.norm.vmax)
    assert _images(u_fig)[0].get_cmap().name == "inferno"
    assert "sr⁻¹" in s_fig.axes[1].get_ylabel() or any("sr⁻¹" in a.get_ylabel() for a in s_fig.axes)


def test_sigma_panel_notes_prior_dominated_null_space(figures, tmp_path):
    from workers.plots.maps import plot_map

    lat, lon = np.linspace(-90, 90, 10), np.arange(20) * 18.0 - 171
    v = np.ones((10, 20))
    plot_map(lat, lon, v, tmp_path / "m.png", title="t", units="population sr-1", sigma=v,
             sigma_note="σ is prior-dominated in the null space (m = 0 with odd l)")
    texts = [t.get_text() for ax in figures[0].axes for t in ax.texts]
    assert any("prior-dominated" in t and "null space" in t for t in texts)
    labels = [a.get_ylabel() for a in figures[0].axes]
    assert any("population sr⁻¹" in s for s in labels) and not any("sr-1" in s for s in labels)


def test_budget_grid_snr_line_follows_the_table(figures, tmp_path):
    r = CliRunner().invoke(main, ["budget", "--grid", "--snr", "7", "--plot", str(tmp_path / "g.png")])
    assert r.exit_code == 0, r.output
    assert "d_max [lyr] at SNR 7" in r.output
    ax2 = figures[0].axes[1]
    flat = [ln for ln in ax2.get_lines() if np.ptp(ln.get_ydata()) == 0 and len(ln.get_ydata()) == 2]
    assert [float(ln.get_ydata()[0]) for ln in flat] == [7.0]
    assert "SNR 7" in flat[0].get_label()


def test_m_and_block_axes_have_integer_ticks(figures, tmp_path):
    from workers.plots.power_spectrum import plot_power_spectrum

    plot_power_spectrum(np.random.default_rng(0).random((4, 30)), np.arange(4), np.linspace(-2e-6, 2e-6, 30),
                        tmp_path / "p.png")
    from mission.campaign.plots import plot_coverage

    blocks = [SimpleNamespace(fold_phase=np.linspace(0, 6, 50), index=i) for i in range(3)]
    plan = SimpleNamespace(blocks=blocks, coverage=lambda n: np.ones(n), spec=SimpleNamespace(name="x"))
    plot_coverage(plan, tmp_path / "c.png")
    for fig in figures:
        ax = fig.axes[0]
        lo, hi = ax.get_ylim()
        ticks = [t for t in ax.get_yticks() if lo <= t <= hi]
        assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks), ticks


def _fake_inference():
    grid = np.linspace(18, 30, 200) * 3600.0
    stat = np.exp(-((grid / 3600 - 23.94) / 0.3) ** 2)
    pg = SimpleNamespace(period_grid=grid, statistic=stat, period=23.94 * 3600, n_harmonics=4)
    curves, est = {}, {}
    for name, x, v in (("rotation_period", np.linspace(23.9, 24.0, 7) * 3600, 23.94 * 3600),
                       ("edge_offset", np.linspace(1.4e-6, 1.6e-6, 7), 1.5e-6),
                       ("tilt", np.radians(np.linspace(15, 25, 7)), math.radians(20))):
        curves[name] = SimpleNamespace(x=x, log_evidence=-((x - v) / np.ptp(x)) ** 2, kind="profile")
        est[name] = SimpleNamespace(value=v, interval68=(x[2], x[4]), interval95=(x[1], x[5]))
    return SimpleNamespace(periodogram=pg, curves=curves, estimates=est)


def test_periodogram_ticks_readable_and_likelihood_marks_truth(figures, tmp_path):
    from mission.infer import plot_inference

    truth = {"rotation_period": 23.9345, "edge_offset": 1.49e-6, "tilt": 19.5}
    plot_inference(_fake_inference(), tmp_path / "x", truth=truth)
    pg, lk = figures
    ax = pg.axes[0]
    lo, hi = ax.get_xlim()
    labelled = [t.get_text() for t in ax.get_xticklabels() if t.get_text() and lo <= t.get_position()[0] <= hi]
    assert len(labelled) >= 3, labelled  # not only "10"
    want = {0: 23.9345, 1: 1.49, 2: 19.5}  # h, 1e-6, deg: the units the CLI prints
    for i, axl in enumerate(lk.axes):
        xs = [float(ln.get_xdata()[0]) for ln in axl.get_lines() if ln.get_label().startswith("truth")]
        assert xs == [pytest.approx(want[i])], (i, xs)


def test_cli_map_title_uses_ell(figures, tmp_path):
    s = tmp_path / "s.zarr"
    assert CliRunner().invoke(main, ["simulate", "--out", str(s), "--times", "64", "--channels", "40",
                                     "--min-population", "2000000", "--tilt", "20deg"]).exit_code == 0
    r = CliRunner().invoke(main, ["invert", str(s), "--lmax", "4", "--out", str(tmp_path / "m.zarr"),
                                  "--grid", "19x36", "--plot", str(tmp_path / "m.png")])
    assert r.exit_code == 0, r.output
    fig = figures[-1]
    assert "ℓ ≤ 4" in fig.axes[0].get_title() and "<=" not in fig.axes[0].get_title()
    assert any("sr⁻¹" in a.get_ylabel() for a in fig.axes)
