"""The one request-body parser for specs: every route that takes a spec (``POST /campaigns``,
``/campaigns/validate``, ``/studies``, ``/studies/validate``) reads it with :func:`spec_body`.

A spec is YAML or JSON, as on the command line (``technomap campaign run spec.yaml``):
``Content-Type: application/json`` (or ``+json``) is read by the JSON parser (then by YAML,
should a client label YAML as JSON), any other type (``application/yaml``, ``text/yaml``,
``text/plain``, a form type, none) by YAML, which reads JSON too.
Bad text is a 422 with one ``<root>: ...`` line; a document that is not a mapping is refused
later, by admission, with the same line as before. YAML anchors/aliases are refused: a spec
never needs them and a few hundred bytes of nested aliases expand to billions of nodes.
"""
from __future__ import annotations

import json
from typing import Any

import yaml
from fastapi import Request

from .security import Rejected

YAML_TYPE = "application/yaml"
#: the 422 line for a document that is not a mapping (a list, a number, a bare string)
NOT_A_MAPPING = "<root>: Input should be a valid dictionary: a spec is a mapping of fields (a JSON object or YAML mapping)"
#: the JSON schemas of the two spec kinds (CampaignSpec's is put in the components by app._openapi)
CAMPAIGN_SCHEMA = {"$ref": "#/components/schemas/CampaignSpec"}
STUDY_SCHEMA = {"type": "object", "additionalProperties": True,
                "description": "a study spec: `technomap study example --format json`"}


def is_json(content_type: str | None) -> bool:
    media = (content_type or "").split(";", 1)[0].strip().lower()
    return media == "application/json" or media.endswith("+json")


class NoAliases(yaml.SafeLoader):
    """PyYAML's safe loader, refusing aliases (``*name``)."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            raise yaml.composer.ComposerError(None, None, "YAML aliases (*name) are not accepted in a spec",
                                              self.peek_event().start_mark)
        return super().compose_node(parent, index)


def _yaml(text: str) -> Any:
    try:
        return yaml.load(text, Loader=NoAliases)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise Rejected(422, [f"<root>: not valid YAML or JSON{where}: {getattr(exc, 'problem', None) or exc}"]) from None


def parse_text(raw: bytes, content_type: str | None = None) -> Any:
    """A spec document from a request body: JSON for a JSON content type, else YAML; 422 otherwise."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise Rejected(422, ["<root>: the spec must be UTF-8 text"]) from None
    try:
        if is_json(content_type):
            try:
                return json.loads(text)
            except json.JSONDecodeError as exc:
                try:  # YAML sent as JSON (a client's default content type): still a spec
                    return _yaml(text)
                except Rejected:
                    raise Rejected(422, [f"<root>: not valid JSON (line {exc.lineno}, column {exc.colno}): "
                                         f"{exc.msg}"]) from None
        return _yaml(text)
    except RecursionError:
        raise Rejected(422, ["<root>: the spec is nested too deeply"]) from None


async def spec_body(request: Request) -> Any:
    """FastAPI dependency: the request's spec document, parsed (see the module docstring)."""
    return parse_text(await request.body(), request.headers.get("content-type"))


def spec_request_body(json_schema: dict, description: str) -> dict:
    """``openapi_extra`` documenting a spec body in both media types."""
    return {"requestBody": {"required": True, "description": description, "content": {
        "application/json": {"schema": json_schema},
        YAML_TYPE: {"schema": {"type": "string", "description": "the same spec as YAML"}}}}}
