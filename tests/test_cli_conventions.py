"""CLI conventions (issue 17): one output flag, one name per concept, help everywhere,
typo hints, pointers to the right command, --no-plots honoured, phase-level progress.

Commands run through click's CliRunner (stdout is not a terminal there, so progress comes
as log lines) and JSON output is parsed by the standard library's ``json``.
"""
from __future__ import annotations

import io
import json
import os

import click
import pytest
import yaml
from click.testing import CliRunner

from mission.cli import COMMANDS, main
from mission.cli.progress import Progress

#: commands that print results (all of them but `serve`, and the spec printers `example`)
JSON_COMMANDS = [["campaign", "validate", "{spec}"], ["campaign", "plan", "{spec}"],
                 ["study", "validate", "{study}"], ["study", "plan", "{study}"],
                 ["budget", "--eirp", "1e10W"], ["telescopes"], ["targets"]]


def run(*args, **kw):
    return CliRunner().invoke(main, [str(a) for a in args], **kw)


def walk(cmd=main, path=("technomap",)):
    """(path, command) of every command under ``cmd``, the lazy subcommands included."""
    ctx = click.Context(cmd)
    yield path, cmd
    if isinstance(cmd, click.Group):
        for name in cmd.list_commands(ctx):
            yield from walk(cmd.get_command(ctx, name), path + (name,))


def visible_options(cmd):
    return [p for p in cmd.params if isinstance(p, click.Option) and not p.hidden]


def small_spec(tmp_path, **observation):
    from mission.campaign.spec import dump_spec, example_spec

    doc = yaml.safe_load(dump_spec(example_spec("distant"), "yaml"))
    doc["observation"].update({"nights": 2, "channels": 48, "time_step": "600 s", **observation})
    doc["inversion"]["lmax"] = 4
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_every_command_is_walked():
    names = {path[1] for path, _ in walk() if len(path) > 1}
    assert names == set(COMMANDS)


def test_every_option_has_help():
    missing = [f"{' '.join(path)} {p.opts[0]}" for path, cmd in walk() for p in visible_options(cmd)
               if not (p.help or "").strip()]
    assert not missing, f"options without help: {missing}"


def test_one_flag_name_for_json_and_no_json_flag_shown():
    shown = {(" ".join(path), o) for path, cmd in walk() for p in visible_options(cmd) for o in p.opts}
    assert not [s for s in shown if s[1] == "--json"], "use --format json"
    for path, cmd in walk():
        fmt = [p for p in visible_options(cmd) if "--format" in p.opts]
        if fmt and path[-1] != "example":  # it prints a spec (export's file format is --file-format)
            assert list(fmt[0].type.choices) == ["text", "json"], path


@pytest.mark.parametrize("args", JSON_COMMANDS, ids=lambda a: " ".join(a[:2]))
def test_format_json_prints_one_json_document(args, tmp_path):
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    spec = small_spec(tmp_path)
    study = tmp_path / "study.yaml"
    study.write_text(dump_spec(example_study(), "yaml"))
    argv = [a.format(spec=spec, study=study) for a in args]
    r = CliRunner().invoke(main, argv + ["--format", "json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc
    legacy = CliRunner().invoke(main, argv + ["--json"])  # the old spelling still works, hidden
    assert legacy.exit_code == 0 and json.loads(legacy.stdout) == doc


def test_seti_commands_print_one_json_document(tmp_path):
    """export, import and truth: one JSON document on stdout, the notes on stderr."""
    import csv

    s = tmp_path / "s.zarr"
    r = run("simulate", "--out", s, "--times", "64", "--channels", "40", "--min-population", "2000000",
            "--f0", "1.42GHz", "--snr", "20", "--target", "Proxima Cen b", "--start", "2027-01-15T00:00",
            "--format", "json")
    assert r.exit_code == 0, r.output
    r = run("export", s, "--out", tmp_path / "s.h5", "--telescope", "Parkes", "--split", "32", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["file_format"] == "fbh5" and doc["spectrogram"] == str(s)
    assert [f["path"] for f in doc["files"]] == [str(tmp_path / f"s_{k:04d}.h5") for k in (0, 1)]
    assert all(f["n_spectra"] == 32 and f["n_channels"] == 40 for f in doc["files"])
    assert doc["files"][0]["tstart_mjd"] < doc["files"][1]["tstart_mjd"] and doc["dropped_spectra"] == 0
    assert doc["baseline"]["kind"] == "radiometer" and doc["baseline"]["value"] > 0
    assert "note: baseline radiometer" in r.stderr and "wrote" not in r.stderr
    r = run("export", s, "--out", tmp_path / "s.dat", "--format", "fil")  # the old spelling of the file format
    assert r.exit_code == 2 and "'fil' is not an output format; the file format is --file-format fil" in r.output
    r = run("export", s, "--out", tmp_path / "s.dat", "--file-format", "fil", "--telescope", "Parkes",
            "--format", "json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["file_format"] == "fil" and (tmp_path / "s.dat").exists()
    r = run("import", tmp_path / "s_0000.h5", "--out", tmp_path / "imp.zarr", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["store"] == str(tmp_path / "imp.zarr") and doc["file_format"] == "fbh5"
    assert doc["n_time"] == 32 and doc["n_frequency"] == 40 and doc["f0_hz"] == pytest.approx(1.42e9)
    assert "note: subtracting the export baseline" in r.stderr
    r = run("truth", s, "--out", tmp_path / "t.csv", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    with open(tmp_path / "t.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert doc["csv"] == str(tmp_path / "t.csv") and doc["crossings"] == len(rows) > 0
    assert doc["transmitters"] == len({row["source"] for row in rows}) and doc["hz_columns"] is True
    text = run("truth", s, "--out", tmp_path / "t2.csv")
    assert text.stdout.startswith(f"wrote {tmp_path / 't2.csv'}: {len(rows)} crossings")


def test_campaign_plan_json_has_blocks_with_units(tmp_path):
    doc = json.loads(run("campaign", "plan", small_spec(tmp_path), "--format", "json").stdout)
    assert doc["n_blocks"] == 2 and len(doc["blocks"]) == 2
    assert {"start_mjd", "duration_h", "v_total_min_kms", "noise_sigma"} <= set(doc["blocks"][0])


def test_validate_json_reports_errors_and_suggests_the_nearest_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("target:\n  planet:\n    rotaton_period: 24h\nobservation:\n  chanels: 100\n")
    r = run("campaign", "validate", bad)
    assert r.exit_code == 2
    assert "target.planet.rotaton_period: unknown field; did you mean 'rotation_period'?" in r.stderr
    assert "observation.chanels: unknown field; did you mean 'channels'?" in r.stderr
    r = run("campaign", "validate", bad, "--format", "json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 2 and doc["valid"] is False and len(doc["errors"]) == 2


def test_one_name_per_concept_with_hidden_old_spellings():
    ctx = click.Context(main)
    for cmd_name, new, old in (("simulate", "--rotation-period", "--period"), ("infer", "--rotation-period", "--period"),
                               ("simulate", "--channel-width", "--dnu"), ("budget", "--channel-width", "--dnu"),
                               ("infer", "--plot-prefix", "--plot")):
        cmd = main.get_command(ctx, cmd_name)
        helptext = cmd.get_help(click.Context(cmd))
        assert new in helptext and f"{old} " not in helptext.replace(new, ""), (cmd_name, old)
    a = run("budget", "--eirp", "1e10W", "--channel-width", "10Hz", "--format", "json")
    b = run("budget", "--eirp", "1e10W", "--dnu", "10Hz", "--format", "json")
    assert json.loads(a.stdout) == json.loads(b.stdout)


def test_simulate_rotation_period_and_channel_width(tmp_path):
    out = tmp_path / "s.zarr"
    r = run("simulate", "--out", out, "--times", "40", "--channels", "16", "--rotation-period", "10h",
            "--f0", "1GHz", "--channel-width", "1Hz", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["n_time"] == 40 and doc["n_frequency"] == 16
    import xarray as xr

    ds = xr.open_zarr(out, consolidated=False)
    assert float(ds.attrs["rotation_period_s"]) == pytest.approx(36000.0)


def test_invert_on_a_campaign_store_points_to_campaign_invert(tmp_path):
    import zarr

    store = tmp_path / "campaign.zarr"
    zarr.open_group(str(store), mode="w").attrs["technomap_product"] = "campaign"
    r = run("invert", store)
    assert r.exit_code == 2
    last = r.output.strip().splitlines()[-1]
    assert f"technomap campaign invert {store}" in last and "Traceback" not in r.output


# -- progress -----------------------------------------------------------------------------------------

class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_first_eta_is_not_extrapolated_from_the_start_up():
    """108 points, the first after 10 s of start-up, then 0.1 s each: a 21-s run."""
    clock, out = FakeClock(), io.StringIO()
    with Progress(("campaigns",), stream=out, tty=False, every=0, heartbeat=0, clock=clock) as p:
        p.phase("campaigns")
        etas = []
        for done in range(1, 109):
            clock.t = 10.0 + 0.1 * (done - 1)
            p.advance(done, 108)
            etas.append(p.eta(done, 108))
    assert etas[0] is None  # one update: no rate yet
    assert etas[1] == pytest.approx(10.6, rel=0.01)  # 106 left at 0.1 s each
    assert max(e for e in etas if e is not None) < 11


def test_progress_log_lines_without_a_terminal():
    clock, out = FakeClock(), io.StringIO()
    with Progress(("plan", "blocks", "map"), stream=out, tty=False, every=0, heartbeat=0, clock=clock) as p:
        p.phase("plan")
        clock.t = 1.0
        p.phase("blocks")
        for i in (1, 2):
            clock.t += 2
            p.advance(i, 2, "blocks")
        p.phase("map")
        clock.t += 6
    text = out.getvalue()
    assert "\r" not in text and "\033" not in text
    for line in ("[1/3] plan ...", "[1/3] plan done in 1.0 s", "[2/3] blocks 2/2 blocks (100%)",
                 "[2/3] blocks done in 4.0 s", "[3/3] map done in 6.0 s", "finished in 11.0 s"):
        assert line in text, text


def test_progress_heartbeat_during_a_silent_phase():
    out = io.StringIO()
    import time

    with Progress(("infer",), stream=out, tty=False, heartbeat=0.2) as p:
        p.phase("infer")
        time.sleep(0.7)
    assert "[1/1] infer still running" in out.getvalue()


@pytest.mark.cluster
def test_campaign_run_no_plots_writes_no_png_and_reports_every_phase(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    spec = small_spec(tmp_path)
    r = run("campaign", "run", spec, "--out", "c.zarr", "--workers", "1", "--no-plots", "--format", "json")
    assert r.exit_code == 0, r.output
    assert not list(tmp_path.glob("*.png")), os.listdir(tmp_path)
    doc = json.loads(r.stdout)
    assert doc["blocks"] == {"total": 2, "computed": 2, "skipped": 0, "seconds": doc["blocks"]["seconds"]}
    assert doc["dask_dashboard"].startswith("http://127.0.0.1:")
    for phase in ("[1/5] plan", "[2/5] cluster", "[3/5] blocks", "[4/5] stack", "[5/5] map"):
        assert f"{phase} done in" in r.stderr, r.stderr
    assert "plots" not in r.stderr
    r = run("campaign", "invert", "c.zarr", "--no-plots")
    assert r.exit_code == 0 and not list(tmp_path.glob("*.png"))
    r = run("campaign", "status", "c.zarr", "--format", "json")
    assert json.loads(r.stdout) == {"store": "c.zarr", "done_blocks": 2, "total_blocks": 2, "damaged_blocks": {}}


@pytest.mark.cluster
def test_study_run_reports_every_phase(tmp_path, monkeypatch):
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    doc = yaml.safe_load(dump_spec(example_study(), "yaml"))
    doc["base"]["observation"].update(channels=40, time_step="1436.068176 s")
    doc["base"]["inversion"]["lmax"] = 3
    doc["base"]["transmitters"]["min_population"] = 2000000
    doc.update(axes={"telescope": ["SKA1-Mid", "GBT"], "nights": [1]}, replicates=1)
    (tmp_path / "study.yaml").write_text(yaml.safe_dump(doc))
    r = run("study", "run", "study.yaml", "--out", "s.zarr", "--workers", "1", "--format", "json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["computed"] == 2 and list(out["phase_seconds"]) == ["plan", "cluster", "campaigns", "summary"]
    for line in ("[1/4] plan done in", "[2/4] cluster done in", "[3/4] campaigns 2/2 campaigns (100%)",
                 "[3/4] campaigns done in", "[4/4] summary done in", "finished in"):
        assert line in r.stderr, r.stderr


def test_progress_on_a_terminal_redraws_one_line_while_a_phase_is_silent():
    import time

    out = io.StringIO()
    with Progress(("infer",), stream=out, tty=True) as p:
        p.phase("infer")
        time.sleep(1.3)
    text = out.getvalue()
    assert "\r\033[K[1/1] infer ... 1.0 s" in text and text.count("\n") == 3  # start, done, finished
