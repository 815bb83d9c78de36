"""``/docs`` without the internet: Swagger UI's assets served from an installed package.

FastAPI's default ``/docs`` page loads swagger-ui from a CDN, so it is blank offline (on a
cluster node, behind a firewall). The ``swagger-ui-bundle-v2`` package ships the same files
(swagger-ui 5.x, Apache-2.0, licence in its dist-info); they are mounted at
:data:`ASSETS` and the page points there. ReDoc (CDN only) is not offered.

The page has no inline script or style: Swagger UI is started by ``static/docs-init.js``
(the OpenAPI URL is a ``data-`` attribute), so ``/docs`` carries the dashboard's own
Content-Security-Policy (``script-src 'self'``, no CDN; see :mod:`.security`).
"""
from __future__ import annotations

import html

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

#: URL prefix of the swagger-ui assets
ASSETS = "/swagger-ui"

PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1.0">
<title>{title}</title>
<link rel="stylesheet" href="{assets}/swagger-ui.css">
<link rel="icon" type="image/png" href="{assets}/favicon-32x32.png">
</head>
<body>
<div id="swagger-ui" data-openapi-url="{openapi}"></div>
<script src="{assets}/swagger-ui-bundle.js"></script>
<script src="/static/docs-init.js"></script>
</body>
</html>
"""


def install_docs(app: FastAPI) -> None:
    """Serve the Swagger UI page at ``/docs`` and its assets under :data:`ASSETS` (create the
    app with ``docs_url=None, redoc_url=None``)."""
    from swagger_ui_bundle import swagger_ui_path

    app.mount(ASSETS, StaticFiles(directory=str(swagger_ui_path)), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    def docs():
        return HTMLResponse(PAGE.format(title=html.escape(f"{app.title}: API docs"), assets=ASSETS,
                                        openapi=html.escape(app.openapi_url)))
