"""Routes the dashboard needs beyond the job API: validate-only (YAML or JSON, read by
:mod:`.body` as every spec route), example specs as YAML, and one job's details (its spec,
store path, map summary).

All behind the token (the app's ``api`` dependencies are repeated here); registered by
``create_app`` with one ``include_router``.
"""
from __future__ import annotations

import json
from typing import Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import PlainTextResponse

from .admission import admit, off_loop
from .body import CAMPAIGN_SCHEMA, spec_body, spec_request_body
from .queue import STORE_NAME, job_store_path
from .security import check_job_id, require_token, store_group_under

router = APIRouter(dependencies=[Depends(require_token)])


@router.post("/campaigns/validate", tags=["jobs"],
             responses={422: {"description": "invalid spec: one 'field.path: message' per error"}},
             openapi_extra=spec_request_body(CAMPAIGN_SCHEMA, "a campaign spec, JSON or YAML"))
async def validate_campaign(request: Request, data: Any = Depends(spec_body)) -> dict[str, Any]:
    """Check a campaign spec (YAML or JSON body) exactly as ``POST /campaigns`` would, without
    queueing it; return the spec as JSON with defaults filled in, and the plan's size."""
    spec, plan = await off_loop(admit, data, request.app.state.settings)  # admission's own threads
    return {"valid": True, "name": spec.name, "spec_hash": plan.spec_hash, "blocks": plan.n_blocks,
            "pixels": plan.pixels, "spec": spec.model_dump(mode="json")}


@router.get("/campaigns/example.yaml", tags=["jobs"], response_class=PlainTextResponse)
def example_campaign_yaml(observer: Literal["ground", "network", "moon", "distant", "moon_reflection"] = "distant"
                          ) -> PlainTextResponse:
    """The example spec as YAML (``technomap campaign example --observer ...``)."""
    from mission.campaign.spec import dump_spec, example_spec

    return PlainTextResponse(dump_spec(example_spec(observer), "yaml"), media_type="application/yaml")


def map_summary(store) -> dict[str, Any] | None:
    """The map group's inversion summary (None until the map is written)."""
    import zarr

    try:
        attrs = dict(zarr.open_group(str(store), path="map", mode="r").attrs)
    except Exception:  # noqa: BLE001 - no map group yet (or being written)
        return None
    keys = ("method", "lmax", "n_constrained", "null_space", "regularization", "regularization_name",
            "truth_mode_correlation", "truth_map_correlation", "truth_full_map_correlation",
            "unseen_longitude_fraction", "unseen_longitudes_deg")
    out = {k: attrs.get(k) for k in keys}
    if out["lmax"] is not None:
        out["n_modes"] = (int(out["lmax"]) + 1) ** 2
    return out


@router.get("/jobs/{job_id}/details", tags=["jobs"], responses={404: {"description": "no such job"}})
def job_details(job_id: str, request: Request) -> dict[str, Any]:
    """The job's spec, where its campaign store is on the server, and its map's summary
    (constrained modes, null space, correlations with the catalogue truth)."""
    store = request.app.state.store
    check_job_id(job_id)
    if store.get(job_id) is None:
        raise HTTPException(404, "no such job")
    spec = store.spec(job_id)
    root = request.app.state.settings.data_root
    path = job_store_path(root, job_id)
    summary = None
    if isinstance(path, str):  # object storage: no links to follow
        summary = map_summary(path)
    else:
        try:  # the download's confinement: a map group linked out of the data root is never read
            summary = map_summary(store_group_under(root, job_id, STORE_NAME, "map"))
        except HTTPException:
            summary = None
    return {"spec": json.loads(spec) if isinstance(spec, str) else spec,
            "store": path if isinstance(path, str) else str(path), "map": summary}
