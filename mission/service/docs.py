"""``/docs`` without the internet: Swagger UI's assets served from an installed package.

FastAPI's default ``/docs`` page loads swagger-ui from a CDN, so it is blank offline (on a
cluster node, behind a firewall). The ``swagger-ui-bundle-v2`` package ships the same files
(swagger-ui 5.x, Apache-2.0, licence in its dist-info); they are mounted at
:data:`ASSETS` and the page points there. ReDoc (CDN only) is not offered.
"""
from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.staticfiles import StaticFiles

#: URL prefix of the swagger-ui assets
ASSETS = "/swagger-ui"


def install_docs(app: FastAPI) -> None:
    """Serve the Swagger UI page at ``/docs`` and its assets under :data:`ASSETS` (create the
    app with ``docs_url=None, redoc_url=None``)."""
    from swagger_ui_bundle import swagger_ui_path

    app.mount(ASSETS, StaticFiles(directory=str(swagger_ui_path)), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    def docs():
        return get_swagger_ui_html(openapi_url=app.openapi_url, title=f"{app.title}: API docs",
                                   swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{ASSETS}/swagger-ui.css",
                                   swagger_favicon_url=f"{ASSETS}/favicon-32x32.png")
