"""Campaign spec models: examples, units, field-path errors, the CLI."""
import json

import pytest
import yaml
from click.testing import CliRunner

from mission.cli import main
from mission.campaign.spec import CampaignSpec, SpecError, dump_spec, example_spec, parse_spec


@pytest.mark.parametrize("kind", ["ground", "moon", "distant"])
def test_examples_round_trip(kind):
    s = example_spec(kind)
    for fmt in ("yaml", "json"):
        assert parse_spec(yaml.safe_load(dump_spec(s, fmt))) == s


def test_quantity_strings_convert_to_the_canonical_unit():
    s = CampaignSpec(target={"planet": {"radius": "6371000 m", "rotation_period": "2 d", "tilt": "0.5 rad"},
                             "distance": "10 lyr"})
    assert s.target.planet.radius == pytest.approx(6371.0)
    assert s.target.planet.rotation_period == pytest.approx(48.0)
    assert s.target.planet.tilt == pytest.approx(28.6479, abs=1e-3)
    assert s.target.distance == pytest.approx(3.0660, abs=1e-3)  # pc


def test_every_error_has_a_field_path():
    with pytest.raises(SpecError) as exc:
        parse_spec({"observation": {"nights": 0, "f0": "10 s"}, "target": {"planet": {"tilt": 200}},
                    "observer": {"kind": "ground", "telescope": "Foo"}, "bogus": 1})
    lines = exc.value.lines
    text = "\n".join(lines)
    assert "observation.nights: " in text and "greater than or equal to 1" in text
    assert "observation.f0: " in text and "expected frequency" in text
    assert "target.planet.tilt: " in text and "180" in text
    assert "observer: unknown telescope 'Foo'" in text and "SKA1-Mid" in text
    assert "bogus: " in text


def test_unknown_target_lists_known_names():
    with pytest.raises(SpecError, match="Proxima Cen b"):
        parse_spec({"target": {"name": "Vulcan"}})


def test_spec_hash_changes_with_content():
    a, b = example_spec("distant"), example_spec("distant").model_copy(update={"seed": 1})
    assert a.spec_hash() != b.spec_hash() and a.spec_hash() == example_spec("distant").spec_hash()


def test_cli_example_and_validate(tmp_path):
    r = CliRunner().invoke(main, ["campaign", "example", "--observer", "moon", "--format", "json"])
    assert r.exit_code == 0
    spec = tmp_path / "moon.json"
    spec.write_text(r.output)
    assert json.loads(r.output)["observer"]["kind"] == "moon"
    r = CliRunner().invoke(main, ["campaign", "validate", str(spec)])
    assert r.exit_code == 0 and "valid" in r.output
    bad = tmp_path / "bad.yaml"
    bad.write_text("observation:\n  nights: -3\n  channels: 1\n")
    r = CliRunner().invoke(main, ["campaign", "validate", str(bad)])
    assert r.exit_code == 2
    assert "observation.nights" in r.output and "observation.channels" in r.output
    assert "Traceback" not in r.output
