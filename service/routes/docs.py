"""/docs without internet: Swagger UI served from the installed `fastapi-offline`
package's static files, under /docs/assets/ (guarded like /docs). No /redoc: its bundle
loads a logo from a CDN."""

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse

ASSETS = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css",
          "favicon.png": "image/png"}


def assets_dir() -> Path:
    import fastapi_offline

    return Path(fastapi_offline.__file__).resolve().parent / "static"


def router(app):
    r = APIRouter(include_in_schema=False)
    base = "/docs/assets"

    @r.get("/docs")
    def swagger():
        return get_swagger_ui_html(
            openapi_url=app.openapi_url, title=f"{app.title} API",
            swagger_js_url=f"{base}/swagger-ui-bundle.js",
            swagger_css_url=f"{base}/swagger-ui.css",
            swagger_favicon_url=f"{base}/favicon.png",
            swagger_ui_parameters={"validatorUrl": None})

    @r.get(base + "/{name}")
    def asset(name: str):
        if name not in ASSETS:
            raise HTTPException(404, f"no documentation asset {name!r}")
        return FileResponse(assets_dir() / name, media_type=ASSETS[name],
                            headers={"Cache-Control": "public, max-age=86400"})

    return r
