"""Receiver bands (issue 13, also): an SEFD per band, the band holding f0 chosen, an f0 outside every band refused.

References outside the code: the catalogue's own quoted SEFD (``sefd_jy`` at ``sefd_freq``)
must be the SEFD of the band holding ``sefd_freq``; the noise σ of the link budget is
computed here from paper Eq. 17's radiometer form σ ∝ SEFD (everything else equal).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from mission.catalogs import BandError, Telescope, telescopes
from mission.campaign.spec import SpecError, dump_spec, example_spec, parse_spec


def test_every_catalogue_telescope_has_sourced_bands_and_its_quoted_sefd_is_its_band_sefd():
    for t in telescopes():
        assert t.bands and t.sources["bands"].strip()
        src = t.sources["bands"].lower()
        assert src.startswith("estimate") or src.startswith("d:") or "(" in src  # estimate mark or a citation
        quoted = t.band_at(t.sefd_freq)  # the band holding the quoted frequency carries the quoted SEFD
        assert quoted.sefd_jy == pytest.approx(t.sefd.to_value("Jy"))


def test_band_choice_and_sefd_follows_the_band():
    t = Telescope.from_dict(dict(name="two-band", sefd_jy=10.0, sefd_freq_ghz=1.4, lat_deg=0, lon_deg=0, height_m=0,
                                 min_elevation_deg=10, bands="L:1-2:10; S:2.2-4:25"))
    assert t.band_at(1.42).name == "L" and t.sefd_at(1.42).to_value("Jy") == 10.0
    assert t.band_at(3.0).name == "S" and t.sefd_at(3.0).to_value("Jy") == 25.0
    with pytest.raises(BandError, match=r"^f0: 2.1 GHz is outside every receiver band of two-band \(L 1-2 GHz"):
        t.band_at(2.1)


def _budget_spec(f0, telescope):
    d = json.loads(dump_spec(example_spec("ground"), "json"))
    d["observer"]["telescope"] = telescope
    d["observation"].update(f0=f0, nights=1)
    d["noise"] = {"kind": "link_budget", "eirp_per_person": 1.0}
    return d


def test_plan_link_budget_uses_the_sefd_of_the_band_holding_f0():
    from mission.campaign.planner import plan_campaign

    user = {"name": "two-band", "sefd": 10.0, "lat": -30.7211, "lon": 21.4111, "height": 1050, "min_elevation": 15,
            "bands": "L:1-2:10; S:2.2-4:25"}
    lo = plan_campaign(parse_spec(_budget_spec(1.42, user)))
    hi = plan_campaign(parse_spec(_budget_spec(3.0, user)))
    assert (lo.sefd_jy, lo.band, hi.sefd_jy, hi.band) == (10.0, "L", 25.0, "S")
    # radiometer equation: ΔS = SEFD / sqrt(n_pol Δν Δt) [Jy], so the flux per channel ΔS·Δν ∝ SEFD·sqrt(Δν);
    # the channel width Δν is the fractional step × f0
    ratio = hi.blocks[0].noise_sigma / lo.blocks[0].noise_sigma
    assert ratio == pytest.approx(25.0 / 10.0 * np.sqrt(3.0 / 1.42), rel=1e-9)


def test_f0_outside_every_band_is_refused_naming_field_and_bands():
    with pytest.raises(SpecError) as e:
        parse_spec(_budget_spec(3.0, "GBT"))
    assert e.value.lines == ["observation.f0: 3 GHz is outside every receiver band of GBT (L 1.15-1.73 GHz (10 Jy)); "
                             "choose observation.f0 inside a band or another telescope"]
    parse_spec(_budget_spec(1.42, "GBT"))  # inside the L band: accepted


def test_cli_budget_and_simulate_refuse_an_f0_outside_the_bands_in_one_line(tmp_path):
    from mission.cli import main

    run = CliRunner().invoke
    r = run(main, ["budget", "--eirp", "1e10W", "--telescope", "GBT", "--f0", "3GHz"])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "Error: --f0: 3 GHz is outside every receiver band of GBT (L 1.15-1.73 GHz" in r.output
    ok = run(main, ["budget", "--eirp", "1e10W", "--telescope", "GBT", "--f0", "1.42GHz"])
    assert ok.exit_code == 0 and "GBT, L band 1.15-1.73 GHz" in ok.output
    r = run(main, ["simulate", "--out", str(tmp_path / "x.zarr"), "--telescope", "GBT", "--f0", "3GHz",
                   "--distance", "10lyr", "--eirp-per-person", "1W"])
    assert r.exit_code != 0 and "Traceback" not in r.output
    assert [ln for ln in r.output.splitlines() if ln.strip()] == [
        "Error: --f0: 3 GHz is outside every receiver band of GBT (L 1.15-1.73 GHz (10 Jy)); choose --f0 inside a "
        "band or another telescope"]


def test_telescopes_command_lists_every_band_from_the_csv():
    """`technomap telescopes` shows each telescope's receiver bands; the expected text is built here from
    the raw ``bands`` column of telescopes.csv read with the csv module (not from the parsed catalogue)."""
    import csv
    from importlib.resources import files

    from mission.cli import main

    rows = list(csv.DictReader(files("mission.catalogs").joinpath("telescopes.csv").open(encoding="utf-8")))
    out = CliRunner().invoke(main, ["telescopes"]).output
    lines = out.splitlines()
    for row in rows:
        i = next(k for k, line in enumerate(lines) if line.startswith(row["name"] + " "))
        shown = lines[i + 1]
        assert shown.strip().startswith("bands:")
        for entry in row["bands"].split(";"):
            name, span, sefd = entry.strip().split(":")
            lo, hi = span.split("-")
            assert f"{name} {float(lo):g}-{float(hi):g} GHz ({float(sefd):g} Jy)" in shown, (row["name"], shown)
