"""The browser viewer: a small HTTP + WebSocket bridge (aiohttp) to the StreamFrames rpc.

    cube3 serve --web [--web-port 8080]          the gRPC server and the viewer in one process
    python -m cube3_app.web --server HOST:PORT --port 8080   the viewer alone, for a server elsewhere

GET /            the page (static/index.html + viewer.js): drag to orbit, scroll to zoom, mode and
                 preset menus, a time slider over a 4D series, fps and latency
GET /healthz     "ok"
GET /ws?dataset=NAME[&size=PX][&token=T]   one WebSocket per page (a server with a bearer token
                 needs the same token from the page: open /?dataset=NAME&token=T): JSON updates
                 in ({"type": "view", ...}), for each frame a JSON header ({"type": "frame", ...})
                 then the JPEG bytes out; {"type": "info"} whenever
                 the dataset (its recorded time steps) changes. Each socket has its own session and
                 StreamFrames call, so the server's latest-wins rule keeps every page fresh.
"""
from .bridge import WebViewer, create_app, start_web_viewer

__all__ = ["WebViewer", "create_app", "start_web_viewer"]
