"""The committed JSON Schemas must match the spec models (regenerate: python -m mission.schemas)."""
import json

import pytest

from mission.schemas import SCHEMA_DIR, render, schemas


@pytest.mark.parametrize("name", sorted(schemas()))
def test_committed_schema_matches_models(name):
    path = SCHEMA_DIR / name
    assert path.exists(), f"{path} missing: run python -m mission.schemas"
    assert path.read_text() == render(schemas()[name]), f"{name} drifted from the models: run python -m mission.schemas"


def test_schema_documents_units_and_bounds():
    s = schemas()["campaign.schema.json"]
    text = json.dumps(s)
    assert "[km]" in text and "[deg]" in text and "[h]" in text
    tilt = s["$defs"]["PlanetSpec"]["properties"]["tilt"]
    assert tilt["anyOf"][0]["maximum"] == 180 and tilt["x-unit"] == "deg"
