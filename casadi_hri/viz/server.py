"""The Meshcat server of ``replay --serve`` and ``run --viz``, listening on one address only (default 127.0.0.1).

Meshcat's own server binds its web port on every address (0.0.0.0 and ::); this one binds the web port on the given
host and the ZeroMQ command port on 127.0.0.1 always. Run as ``python -m casadi_hri.viz.server --host H``; it
prints ``zmq_url=...`` and ``web_url=...`` lines, then serves until killed, or with ``--end-with-stdin`` until its
standard input closes (the parent that started it, which holds the other end, ended).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from typing import Any

LOOPBACK = "127.0.0.1"


def _bridge(host: str) -> Any:
    """A Meshcat ZMQ/WebSocket bridge whose web server listens on ``host`` only."""
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class Bridge(ZMQWebSocketBridge):
        def make_app(self) -> Any:
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kwargs: listen(port, address=host, **kwargs)
            return app

    bridge = Bridge(host=LOOPBACK)
    if host != LOOPBACK:
        bridge.web_url = bridge.web_url.replace(f"//{LOOPBACK}:", f"//{host}:", 1)
    return bridge


def _exit_at_end_of_input() -> None:
    """End this server once its standard input closes: the parent holds the other end and closes it by ending."""
    while sys.stdin.buffer.read(4096):
        pass
    os._exit(0)  # the server loop runs in the main thread; nothing of it needs to be saved


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default=LOOPBACK, help="address of the web server (default: 127.0.0.1)")
    parser.add_argument("--end-with-stdin", action="store_true", help="exit when standard input closes")
    args = parser.parse_args(argv)
    bridge = _bridge(args.host)
    if args.end_with_stdin:
        threading.Thread(target=_exit_at_end_of_input, daemon=True).start()
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
