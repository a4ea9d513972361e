"""The teleop page outside notebooks: ``python -m dp_lab teleop --task Lift`` serves it on localhost.

The page (``static/page.html``) runs the widget's own front end over a WebSocket, so the keys, the
gamepad, the buttons and the saved files are the same as in a notebook. The server listens on
127.0.0.1 only, runs one :class:`TeleopSession`, and sends every frame to every open page.

As a local server should, like Jupyter's: the address it prints carries a random token, and the page
passes it to the WebSocket itself. A request whose Host is not this server (DNS rebinding), a
WebSocket from a page of another origin, and one with a missing or wrong token are refused (403)
before anything is sent. Every message is checked (:mod:`.messages`); a bad one gets an error back,
and only that client sees it. When a page goes away, whatever it held is released.
"""

from __future__ import annotations

import hmac
import http
import json
import secrets
import struct
import threading
import webbrowser
from pathlib import Path
from urllib.parse import parse_qs

from .pointer import config_message, open_session

__all__ = ["serve", "TeleopServer"]

STATIC = Path(__file__).parent / "static"
FILES = {"/": ("page.html", "text/html"), "/teleop.js": ("teleop.js", "text/javascript"),
         "/teleop.css": ("teleop.css", "text/css")}


class TeleopServer:
    """A TeleopSession (a PointerSession for Push-T) behind an HTTP + WebSocket server on 127.0.0.1:``port``
    (0: any free port)."""

    def __init__(self, port: int = 8765, **session_kwargs):
        from websockets.sync.server import serve as ws_serve

        self.clients: set = set()
        self.lock = threading.Lock()
        self.session = open_session(on_frame=self._frame, **session_kwargs)   # by mouse for Push-T, else keys
        try:
            self.server = ws_serve(self._client, "127.0.0.1", port, process_request=self._http, compression=None,
                                   max_size=2**20)
        except OSError as exc:
            self.session.close()
            raise OSError(exc.errno, f"can't listen on 127.0.0.1:{port} ({exc.strerror}); pass --port with "
                          "a free port, or 0 for any") from None
        self.port = self.server.socket.getsockname()[1]
        self.token = secrets.token_urlsafe(18)
        self.base = f"http://127.0.0.1:{self.port}/"
        self.url = f"{self.base}?token={self.token}"                       # what to open: the page, with its token
        self.ws_url = f"ws://127.0.0.1:{self.port}/ws?token={self.token}"
        self.hosts = {f"127.0.0.1:{self.port}", f"localhost:{self.port}"}
        self.origins = {f"http://{h}" for h in self.hosts}
        self.thread = threading.Thread(target=self.server.serve_forever, name="dp_lab-teleop-http", daemon=True)
        self.thread.start()

    def _http(self, connection, request):
        path, _, query = request.path.partition("?")
        token = parse_qs(query).get("token", [""])[0]
        if request.headers.get("Host") not in self.hosts:
            return connection.respond(http.HTTPStatus.FORBIDDEN, "teleop answers only 127.0.0.1 and localhost\n")
        if path == "/ws":
            origin = request.headers.get("Origin")
            if origin not in self.origins:
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"a page from {origin} may not drive teleop\n")
            if not hmac.compare_digest(token, self.token):
                return connection.respond(http.HTTPStatus.FORBIDDEN, "a missing or wrong teleop token\n")
            return None                                   # the WebSocket handshake goes on
        if path == "/" and not hmac.compare_digest(token, self.token):
            return connection.respond(http.HTTPStatus.FORBIDDEN, "open the address `python -m dp_lab teleop` "
                                      "printed: it carries the page's token\n")
        if path == "/favicon.ico":
            return connection.respond(http.HTTPStatus.NO_CONTENT, "")
        if path not in FILES:
            return connection.respond(http.HTTPStatus.NOT_FOUND, f"no such page: {path}\n")
        name, kind = FILES[path]
        response = connection.respond(http.HTTPStatus.OK, (STATIC / name).read_text())
        del response.headers["Content-Type"]
        response.headers["Content-Type"] = f"{kind}; charset=utf-8"
        response.headers["Cache-Control"] = "no-store"
        return response

    def _client(self, ws) -> None:
        with self.lock:
            self.clients.add(ws)
        try:
            for text in ws:
                try:
                    msg = json.loads(text) if isinstance(text, str) else None
                    if isinstance(msg, dict) and msg.get("type") == "hello":
                        self._send(ws, json.dumps(config_message(self.session)))
                        msg = {"type": "frame"}
                    self.session.send(msg)
                except ValueError as exc:   # bad JSON or a message off the schema: this client is told
                    self._send(ws, json.dumps({"type": "error", "message": str(exc)[:300]}))
        finally:
            with self.lock:
                self.clients.discard(ws)
            self.session.release()

    def _send(self, ws, data) -> None:
        try:
            ws.send(data)
        except Exception:  # noqa: BLE001 - a page that closed; it is dropped from the clients
            with self.lock:
                self.clients.discard(ws)

    def _frame(self, jpeg: bytes, status: dict) -> None:
        head = json.dumps({"type": "frame", "status": status}).encode()
        data = struct.pack(">I", len(head)) + head + jpeg
        with self.lock:
            clients = list(self.clients)
        for ws in clients:
            self._send(ws, data)

    def close(self) -> None:
        self.server.shutdown()
        self.thread.join(5)
        self.session.close()


def serve(task: str = "Lift", robot: str = "Panda", out: str = "demos/human.hdf5", size: int = 128,
          port: int = 8765, open_browser: bool = True) -> None:
    """Serve the teleop page until Ctrl-C; saved demos go to ``out``."""
    server = TeleopServer(port=port, task=task, robot=robot, out=out, size=size)
    print(f"teleop: {task} on {robot}, demos -> {out}; open {server.url} (Ctrl-C stops)", flush=True)
    if open_browser:
        webbrowser.open(server.url)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:                # Ctrl-C is how a session ends: every saved demo is in the file
        pass
    finally:
        saved = server.session.saved_now
        server.close()
    print(f"teleop stopped: {saved} demo{'s' if saved != 1 else ''} saved this session to {out}", flush=True)
