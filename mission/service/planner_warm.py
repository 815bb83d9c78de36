"""Imported by the planners' forkserver (:mod:`.admission`) and nowhere else: importing it plans
the example campaigns once, so every planner process forked from the server starts with
astropy's tables, the ephemerides and the catalogues already loaded (a cold plan costs about
a second more than a warm one, which would count against every submission's budget).
"""
from __future__ import annotations

import logging


def warm() -> None:
    """Plan each example campaign once (failures are logged: planning still works, only colder)."""
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import example_spec

    for observer in ("distant", "ground", "moon"):
        try:
            plan_campaign(example_spec(observer))
        except Exception as exc:  # noqa: BLE001 - a warm-up, never fatal
            logging.getLogger("technomap.service").warning("planner warm-up (%s): %s", observer, exc)


warm()
