"""The technomap campaign service: an HTTP API with a durable job queue and a dashboard.

Modules (one job each)

``settings``  configuration from the environment (``TECHNOMAP_*``) and the CLI;
``security``  bearer token, request and campaign size limits, safe product paths, spec policy;
``jobs``      the job records (SQLite in WAL mode under the data root);
``admission`` a submitted campaign's size bound and its planning, in a killable process, within
              a time budget;
``queue``     FIFO/priority scheduling of jobs onto Dask through :mod:`mission.campaign.pipeline`,
              cancellation and restart reconciliation;
``app``       ``create_app(settings)``: the FastAPI routers and their dependencies;
``static/``   the dashboard page served at ``/``.

Start it with ``technomap serve`` (:mod:`mission.cli.serve`).
"""
