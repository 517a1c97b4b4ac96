"""GET / (the operator's page) and its two static files, shipped in the package: no build, no CDN.

Open like /healthz: the page holds no data. It asks the operator for the API key and sends it as
``X-API-Key`` on the calls that do. The Content-Security-Policy allows only this origin's script
and style files (no inline script, nothing fetched from elsewhere).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

router = APIRouter(tags=["page"])

STATIC = Path(__file__).resolve().parent.parent / "static"
ASSETS = {"page.js": "text/javascript", "label.js": "text/javascript", "page.css": "text/css"}
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}


@router.get("/", response_class=FileResponse, include_in_schema=False)
async def page() -> FileResponse:
    """The operator's page: upload a frame, see the overlay, the grasps, the timings; label it."""
    return FileResponse(STATIC / "index.html", media_type="text/html", headers=HEADERS)


@router.get("/static/{name}", response_class=FileResponse, include_in_schema=False)
async def asset(name: str) -> FileResponse:
    """Only the named files: the path never reaches the file system."""
    if name not in ASSETS:
        raise HTTPException(404, "not found")
    return FileResponse(STATIC / name, media_type=ASSETS[name], headers=HEADERS)
