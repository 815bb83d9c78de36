"""Export the JSON Schemas of the spec models to ``schemas/`` (run ``python -m mission.schemas``)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"


def schemas() -> dict[str, dict]:
    """File name → JSON Schema of every exported spec model."""
    from .campaign.spec import CampaignSpec

    out = {"campaign.schema.json": CampaignSpec.model_json_schema()}
    try:
        from .study import StudySpec
    except ImportError:
        StudySpec = None
    if StudySpec is not None:
        out["study.schema.json"] = StudySpec.model_json_schema()
    for name, schema in out.items():
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["$id"] = f"https://technomap.invalid/schemas/{name}"
    return out


def render(schema: dict) -> str:
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv=None) -> int:
    SCHEMA_DIR.mkdir(exist_ok=True)
    for name, schema in schemas().items():
        (SCHEMA_DIR / name).write_text(render(schema))
        print(f"wrote {SCHEMA_DIR / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
