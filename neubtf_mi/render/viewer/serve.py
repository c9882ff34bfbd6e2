"""``neubtf view --serve``: the page served on 127.0.0.1 by the standard library."""

from __future__ import annotations

import http.server

HOST = "127.0.0.1"


def make_server(page: str, port: int = 0) -> http.server.ThreadingHTTPServer:
    """A server of ``page`` at ``/`` on ``127.0.0.1:port`` (0: a free port); not started."""
    body = page.encode("utf-8")

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            if self.path.split("?")[0] not in ("/", "/index.html"):
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):      # quiet: the command prints its address
            pass

    return http.server.ThreadingHTTPServer((HOST, port), Handler)
