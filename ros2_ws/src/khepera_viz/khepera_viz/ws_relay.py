"""A WebSocket front for the Foxglove SDK's server that also speaks the protocol's older name.

foxglove-sdk answers only the subprotocol `foxglove.sdk.v1`; Lichtblick and Foxglove
clients before the SDK offer `foxglove.websocket.v1`, the same protocol under its former
name, and the SDK turns them away with HTTP 400. This front listens where users connect,
accepts either name (the first the client offers that is supported, as the WebSocket
handshake prescribes), and relays every frame unchanged, both ways, to the SDK's server
on a loopback port. A client offering neither gets HTTP 400, as from the SDK.

Pure `websockets` (sync API, one thread per direction of each connection); no ROS.
"""

from __future__ import annotations

import http
import threading

from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.sync.client import connect
from websockets.sync.server import serve

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
SUBPROTOCOLS = (SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL)


def choose_subprotocol(offered) -> str | None:
    """The first subprotocol the client offers that is one of ours, else None."""
    return next((p for p in offered if p in SUBPROTOCOLS), None)


def _offered(request) -> list[str]:
    values = request.headers.get_all("Sec-WebSocket-Protocol")
    return [p.strip() for v in values for p in v.split(",") if p.strip()]


def _pipe(src, dst):
    """Every frame from src to dst until either side closes; then close the other."""
    try:
        for message in src:
            dst.send(message)
    except ConnectionClosed:
        pass
    finally:
        dst.close()
        src.close()


class FoxgloveFront:
    """Listens on host:port and relays each client to the SDK server at ws://127.0.0.1:sdk_port.

    Raises OSError at construction if host:port can't be served (in use, bad address)."""

    def __init__(self, host: str, port: int, sdk_port: int):
        self._upstream = f"ws://127.0.0.1:{sdk_port}"
        # Messages to the client may be camera frames: no size limit from the SDK side,
        # and no compression (images and CDR compress poorly and cost CPU).
        self._server = serve(
            self._relay,
            host,
            port,
            subprotocols=list(SUBPROTOCOLS),
            select_subprotocol=lambda _conn, offered: choose_subprotocol(offered),
            process_request=self._refuse_unsupported,
            compression=None,
        )
        self.port = self._server.socket.getsockname()[1]
        self._thread = threading.Thread(target=self._server.serve_forever, name="foxglove-front", daemon=True)
        self._thread.start()

    @staticmethod
    def _refuse_unsupported(connection, request):
        if choose_subprotocol(_offered(request)) is None:
            return connection.respond(
                http.HTTPStatus.BAD_REQUEST, f"offer one of the subprotocols {', '.join(SUBPROTOCOLS)}\n"
            )
        return None

    def _relay(self, client):
        try:
            with connect(
                self._upstream, subprotocols=[SDK_SUBPROTOCOL], max_size=None, compression=None, open_timeout=10
            ) as upstream:
                back = threading.Thread(target=_pipe, args=(upstream, client), name="foxglove-to-client", daemon=True)
                back.start()
                _pipe(client, upstream)
                back.join(5)
        except (OSError, InvalidHandshake, TimeoutError) as exc:  # the SDK server is gone or refused us
            client.close(1011, f"the Foxglove server is not reachable: {exc}"[:120])

    def stop(self):
        self._server.shutdown()
        self._thread.join(5)
