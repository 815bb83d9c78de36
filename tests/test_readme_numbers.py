"""README.md's quoted numbers are re-measured, not typed (issue 27).

Each test finds a figure *in README.md itself* (a quoted output block, or one specific
sentence found by a regular expression that must match exactly once), re-runs the example
that produced it through the real CLI, as separate ``technomap`` processes, at the seed the
README states (the examples' own: ``seed: 1``, and seeds 1 and 2 for the studies' two
replicates), and compares.

**Tolerance**: a README figure matches when it differs from the measured value by at most one
unit in its own last written digit: 0.994 ± 0.001, 183.6 ± 0.1, ± 13 ± 1, 3.56e9 ± 0.01e9, a
trailing-zero integer such as 180 ± 10. The runs are deterministic at a fixed seed, so this
only absorbs rounding and last-digit BLAS differences between machines; any real drift fails.
Text around the numbers (``≤ 1 blocks (met …)`` against ``≈ 2.291 blocks (interpolated …)``)
must match exactly.

Cost: the link-budget figures run in the default suite (a second). The distant trade study
and the two ``infer`` examples are ``slow``, each run once in a module-scoped fixture shared
by its assertions. The study is the example narrowed to the distance the README quotes
(10 lyr: 54 of the 108 campaigns); a point's numbers do not depend on the rest of the grid
(its seed and forward product are its own), so they are the full example's (checked once: the
10 lyr groups of the full 108-campaign answer and of this one are identical line for line). The
ground study (54 campaigns at real sites) is too long for CI: its figures come from
``benchmarks/bench_example_studies.py --observers ground``, which prints ``study answer`` and
``study report`` for it, and README says which of them have not been re-measured.
"""
from __future__ import annotations

import json
import math
import pathlib
import re
import subprocess
import sys

import pytest
import yaml

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")


def readme() -> str:
    return README.read_text()


def prose() -> str:
    """README with every run of whitespace one space (sentences wrap anywhere)."""
    return re.sub(r"\s+", " ", readme())


def sentence(pattern: str) -> re.Match:
    """The one place in README's prose that ``pattern`` matches (fails on none or several)."""
    found = list(re.finditer(pattern, prose()))
    assert len(found) == 1, f"README: expected exactly one match of {pattern!r}, found {len(found)}"
    return found[0]


def unit_of(text: str) -> float:
    """One unit in the last written digit of a number as README writes it."""
    mant, _, exp = text.lower().lstrip("+-").partition("e")
    scale = 10.0 ** int(exp) if exp else 1.0
    if "." in mant:
        return scale * 10.0 ** -len(mant.split(".")[1])
    zeros = len(mant) - len(mant.rstrip("0")) if mant.strip("0") else 0
    return scale * 10.0 ** zeros


def close(readme_text: str, measured: float) -> bool:
    return abs(float(readme_text) - measured) <= unit_of(readme_text) * (1 + 1e-9)


def check(pairs) -> None:
    """Every (what, README text, measured value); one failure message naming each drifted figure."""
    bad = [f"{what}: README {text}, measured {value:.6g}" for what, text, value in pairs if not close(text, value)]
    assert not bad, "README figures drifted from what the code prints:\n  " + "\n  ".join(bad)


def technomap(*args, cwd=None) -> str:
    res = subprocess.run([sys.executable, "-c", "from mission.cli import main; main()", *map(str, args)],
                         capture_output=True, text=True, cwd=cwd)
    assert res.returncode == 0, f"technomap {' '.join(map(str, args))}: {res.returncode}\n{res.stderr[-3000:]}"
    return res.stdout


# --- the rule itself ---------------------------------------------------------------------------

def test_tolerance_is_one_unit_in_the_last_written_digit():
    assert unit_of("0.994") == pytest.approx(1e-3) and unit_of("183.6") == pytest.approx(0.1)
    assert unit_of("13") == 1 and unit_of("180") == 10 and unit_of("3.56e9") == pytest.approx(1e7)
    assert close("0.994", 0.9945) and not close("0.994", 0.999)
    assert close("183.6", 183.65) and not close("183.6", 200.6)
    assert not close("13", 32.3) and close("32", 32.3) and not close("0.32", 0.344)


def test_line_comparison_names_a_drifted_row():
    out = parse_answer("telescope=GBT, sefd=10 Jy, distance=10 lyr: ceiling map_correlation = 0.999 (noise-free)\n"
                       "   nights [blocks]   time [h]  minimum EIRP [W]\n"
                       "                 9      215.4  ≈ 373.7 W (interpolated between 100 W: q=0.779 and 1000 W: "
                       "q=0.991)\n")
    quoted = parse_answer("telescope=GBT, sefd=10 Jy, distance=10 lyr: ceiling map_correlation = 0.994 (noise-free)\n"
                          "   nights [blocks]   time [h]  minimum EIRP [W]\n"
                          "                 9      215.4  ≈ 395.7 W (interpolated between 100 W: q=0.770 and 1000 W: "
                          "q=0.987)\n")
    problems = compare_answer(quoted, out)
    assert [p.split(",")[0] for p in problems] == ["README 0.994", "README 395.7", "README 0.770", "README 0.987"]
    assert compare_answer(out, out) == []


# --- paper Eq. 17 (default suite) ---------------------------------------------------------------

def test_link_budget_figures():
    m = sentence(r"it gives \*\*(\S+) ly\*\*, not the quoted (\S+) ly \(quote/formula = (\S+)\); the brightest-pixel "
                 r"EIRP for 10 ly, SNR 5, 72 s, 10 Hz is \*\*(\S+) W\*\*, not ≈(\S+) W \(quote/formula = ([\d.]+)\)")
    out = technomap("budget", "--paper-quotes")
    d = re.search(r"paper (\S+) lyr, Eq. 17 gives (\S+) lyr, paper/formula = (\S+)", out)
    e = re.search(r"paper (\S+) W, Eq. 17 gives (\S+) W, paper/formula = (\S+)", out)
    check([("d_max", m[1], float(d[2])), ("paper's d_max", m[2], float(d[1])), ("d_max quote/formula", m[3], float(d[3])),
           ("EIRP", m[4], float(e[2])), ("paper's EIRP", m[5], float(e[1])), ("EIRP quote/formula", m[6], float(e[3]))])


# --- the trade study (slow) ---------------------------------------------------------------------

def skeleton(line: str) -> str:
    return " ".join(NUMBER.sub("#", line).split())


def parse_answer(text: str) -> dict:
    """``study answer`` text → {(group, table, row key): line}; a group's header line has table "ceiling"."""
    rows, group, table = {}, None, None
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("telescope="):
            group, table = s.split(":")[0], None
            rows[(group, "ceiling", None)] = s
        elif s.startswith("EIRP ["):
            table = "min_nights"
        elif s.startswith("nights ["):
            table = "min_eirp"
        elif group and table and s:
            rows[(group, table, s.split()[0])] = s
    return rows


def compare_answer(quoted: dict, measured: dict) -> list[str]:
    problems = []
    for key, line in quoted.items():
        got = measured.get(key)
        if got is None:
            problems.append(f"README row {line!r} is not in the output")
            continue
        if skeleton(line) != skeleton(got):
            problems.append(f"README: {line}\n    output: {got}")
            continue
        for a, b in zip(NUMBER.findall(line), NUMBER.findall(got)):
            if not close(a, float(b)):
                problems.append(f"README {a}, output {b} in\n    README: {line}\n    output: {got}")
    return problems


def study_section() -> str:
    text = readme()
    start = text.index("## A trade study in five minutes")
    return text[start:text.index("\n## ", start + 1)]


def quoted_study() -> tuple[str, str, dict, list]:
    """(the README's ``study answer`` command, its threshold, the quoted output block parsed, the
    ``--quality`` option the command names, as arguments)."""
    sec = study_section()
    cmd = re.search(r"^(technomap study answer \S+ --threshold (\S+)(?: --quality (\S+))?)", sec, flags=re.M)
    block = re.search(r"Output\s.*?\n```\n(.*?)```", sec, flags=re.S)
    assert cmd and block, "README: the trade study section lost its `study answer` command or its output block"
    return cmd[1], cmd[2], parse_answer(block[1]), (["--quality", cmd[3]] if cmd[3] else [])


@pytest.fixture(scope="module")
def distant_study(tmp_path_factory):
    """The example study (``technomap study example``) at the distances README's output block quotes."""
    tmp = tmp_path_factory.mktemp("study")
    _, threshold, quoted, quality = quoted_study()
    spec = yaml.safe_load(technomap("study", "example"))
    lyr = {re.search(r"distance=(\S+) lyr", g)[1] for g, _, _ in quoted}
    spec["axes"]["distance"] = [f"{d} lyr" for d in sorted(lyr)]
    (tmp / "spec.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    store = tmp / "telescope-trade.zarr"
    technomap("study", "run", tmp / "spec.yaml", "--out", store)
    never = sentence(r"the ceiling is ([\d.]+), so `--threshold ([\d.]+)` answers `never`")[2]
    return {"text": technomap("study", "answer", store, "--threshold", threshold, *quality),
            "json": json.loads(technomap("study", "answer", store, "--threshold", threshold, *quality, "--format",
                                         "json")),
            "never": json.loads(technomap("study", "answer", store, "--threshold", never, *quality, "--format",
                                          "json")),
            "lyr": sorted(lyr)}


def group(doc: dict, telescope: str, distance: str) -> dict:
    return next(g for g in doc["groups"] if g["labels"]["telescope"] == telescope and g["labels"]["distance"] == distance)


@pytest.mark.slow
def test_study_answer_block_is_the_output(distant_study):
    """Every line of README's quoted ``study answer`` output is that line of today's output."""
    _, _, quoted, _ = quoted_study()
    problems = compare_answer(quoted, parse_answer(distant_study["text"]))
    assert not problems, "README's study answer block drifted:\n  " + "\n  ".join(problems)


@pytest.mark.slow
def test_study_ceiling_and_never(distant_study):
    """"At lmax L and tilt T the ceiling is C, so --threshold X answers never": every group of the study."""
    m = sentence(r"At lmax (\d+) and tilt (\d+)° the ceiling is ([\d.]+), so `--threshold ([\d.]+)` answers `never`")
    doc = distant_study["never"]
    assert doc["lmax"] == int(m[1])
    check([(f"ceiling {g['labels']}", m[3], g["ceiling"]) for g in doc["groups"]])
    texts = [r["requirement"]["text"] for g in doc["groups"] for r in g["min_nights"] + g["min_eirp"]]
    assert all(t.startswith("never") for t in texts), [t for t in texts if not t.startswith("never")]


@pytest.mark.slow
def test_study_summary_sentence(distant_study):
    m = sentence(r"SKA1-Mid needs one rotation at ≤ (\d+) W per person.*? MeerKAT and GBT need ≈ (\d+)–(\d+) W for one "
                 r"rotation, or ≈ (\d+) W \(MeerKAT\) and ≈ (\d+) W \(GBT\) over nine")
    doc, d = distant_study["json"], f"{distant_study['lyr'][-1]} lyr"

    def eirp(tel, nights):
        r = next(r for r in group(doc, tel, d)["min_eirp"] if r["nights"] == nights)["requirement"]
        return r

    ska = eirp("SKA1-Mid", 1)
    assert ska["bound"] == "at_most", ska["text"]
    check([("SKA1-Mid, 1 rotation", m[1], ska["value"]),
           ("MeerKAT, 1 rotation", m[2], eirp("MeerKAT", 1)["value"]), ("GBT, 1 rotation", m[3], eirp("GBT", 1)["value"]),
           ("MeerKAT, 9 nights", m[4], eirp("MeerKAT", 9)["value"]), ("GBT, 9 nights", m[5], eirp("GBT", 9)["value"])])


# --- technomap infer on the distant example (slow) ------------------------------------------------

@pytest.fixture(scope="module")
def distant_infer(tmp_path_factory):
    """README's first command, ``technomap campaign run`` (the distant example, seed 1), then ``technomap infer``."""
    store = tmp_path_factory.mktemp("infer") / "campaign.zarr"
    technomap("campaign", "run", "--out", store, "--no-plots")
    return json.loads(technomap("infer", store, "--format", "json"))


@pytest.mark.slow
def test_distant_example_infer_holds_the_truth(distant_infer):
    """Each 95 % interval of the out-of-the-box example holds its truth (moved here from test_infer.py
    so that the one ``campaign run`` + ``infer`` serves both this and README's figures)."""
    doc, truth = distant_infer, distant_infer["truth"]
    for name in ("rotation_period", "radius", "tilt", "doppler_span"):
        e = doc[name]
        assert e["interval95"][0] <= truth[name] <= e["interval95"][1], (name, e, truth[name])


@pytest.mark.slow
def test_distant_example_infer_figures(distant_infer):
    m = sentence(r"On the `distant` example(?: \([^)]*\))? it recovers ([\d.]+) ± ([\d.]+) h \(truth ([\d.]+)\), (\d+) ± (\d+) km "
                 r"\((\d+)\) and ([\d.]+) ± ([\d.]+)° \((\d+)°\)")
    doc, truth = distant_infer, distant_infer["truth"]
    P, R, t = doc["rotation_period"], doc["radius"], doc["tilt"]
    check([("period", m[1], P["value"]), ("period sigma", m[2], P["sigma"]), ("true period", m[3], truth["rotation_period"]),
           ("radius", m[4], R["value"]), ("radius sigma", m[5], R["sigma"]), ("true radius", m[6], truth["radius"]),
           ("tilt", m[7], t["value"]), ("tilt sigma", m[8], t["sigma"]), ("true tilt", m[9], truth["tilt"])])
    assert math.isfinite(R["sigma"])


# --- technomap infer on the Moon example (slow) ---------------------------------------------------

@pytest.fixture(scope="module")
def moon_infer(tmp_path_factory):
    store = tmp_path_factory.mktemp("moon") / "moon.zarr"
    technomap("campaign", "run", "moon", "--out", store, "--no-plots")
    return json.loads(technomap("infer", store, "--format", "json"))


@pytest.mark.slow
def test_moon_store_uses_planner_geometry(moon_infer):
    """Earth from the Moon (3 blocks of 24.84 h): the axis comes from the planner per sample, so the
    periodogram's apparent 24.8 h becomes the sidereal period and the radius follows (moved here
    from test_infer.py, sharing its run with README's figures)."""
    doc = moon_infer
    assert doc["periodogram"]["period"] == pytest.approx(24.84, rel=0.01)
    assert doc["tilt"]["fixed"] and doc["sub_observer_latitude"]["fixed"]
    P = doc["rotation_period"]
    assert P["interval95"][0] <= doc["truth"]["rotation_period"] <= P["interval95"][1]
    assert doc["radius"]["value"] == pytest.approx(doc["truth"]["radius"], rel=5e-3)


@pytest.mark.slow
def test_moon_example_infer_figures(moon_infer):
    m = sentence(r"`technomap infer` on the Moon example \(`campaign example --observer moon`\) gives R = (\d+) ± (\d+) km, "
                 r"95 % \[(\d+), (\d+)\] \(truth (\d+);")
    R = moon_infer["radius"]
    check([("Moon radius", m[1], R["value"]), ("Moon radius sigma", m[2], R["sigma"]),
           ("Moon radius 95% low", m[3], R["interval95"][0]), ("Moon radius 95% high", m[4], R["interval95"][1]),
           ("true radius", m[5], moon_infer["truth"]["radius"])])


# --- cadences on the ground example (issue 28) --------------------------------------------------

@pytest.mark.slow
def test_cadence_figures(tmp_path):
    """README's on-source fraction and coverage costs of cadences on the `ground` example,
    re-measured with `campaign example --observer ground` plus the cadence, `campaign plan`."""
    m = sentence(r"ABACAD 5 min / 1 min gives (\S+) on-source and costs no coverage \((\S+) % of 5° bins either way: "
                 r"every bin still gets an ON scan\); 30-min dwells cost (\S+) points \((\S+) %\), AB with 2-h dwells "
                 r"(\S+) points \((\S+) %\)")
    spec = yaml.safe_load(technomap("campaign", "example", "--observer", "ground"))

    def plan(cadence):
        spec["observation"]["cadence"] = cadence
        path = tmp_path / "c.yaml"
        path.write_text(yaml.safe_dump(spec))
        return json.loads(technomap("campaign", "plan", path, "--format", "json"))["cadence"]

    a = plan({"pattern": "ABACAD", "dwell": "5 min", "slew": "1 min"})
    b = plan({"pattern": "ABACAD", "dwell": "30 min", "slew": "1 min"})
    c = plan({"pattern": "AB", "dwell": "2 h", "slew": "5 min"})
    assert a["phase_coverage_cost"] == 0.0
    n = sentence(r"\(period / time step: (\S+) phase bins here\) the short scans do cost: ABACAD 5 min / 1 min reaches "
                 r"(\S+) % of the bins against (\S+) % without a cadence")
    check([("stack bins", n[1], a["stack_phase_bins"]), ("stack coverage", n[2], 100 * a["stack_phase_coverage_with"]),
           ("stack coverage without", n[3], 100 * a["stack_phase_coverage_without"])])
    check([("ABACAD 5 min on-source", m[1], a["on_source_fraction"]),
           ("coverage", m[2], 100 * a["phase_coverage_with"]), ("coverage", m[2], 100 * a["phase_coverage_without"]),
           ("30-min cost", m[3], 100 * b["phase_coverage_cost"]), ("30-min coverage", m[4], 100 * b["phase_coverage_with"]),
           ("2-h cost", m[5], 100 * c["phase_coverage_cost"]), ("2-h coverage", m[6], 100 * c["phase_coverage_with"])])
