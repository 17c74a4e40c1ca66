"""Run the app with uvicorn on a loopback port in a background thread.

Used by the end-to-end tests and the benchmark, and by anyone embedding the
service in a notebook: ``with serve_in_thread(app) as url: ...``. The port
is picked by the kernel (bind to port 0), so parallel test sessions never
collide.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import uvicorn
from fastapi import FastAPI


@contextmanager
def serve_in_thread(
    app: FastAPI, host: str = "127.0.0.1", start_timeout_s: float = 30.0
) -> Iterator[str]:
    """Serve ``app`` until the block ends; yields its base URL ``http://host:port``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(app, log_level="warning", lifespan="on", access_log=False)
    )
    thread = threading.Thread(
        target=server.run, kwargs={"sockets": [sock]}, name="uvicorn", daemon=True
    )
    thread.start()
    deadline = time.monotonic() + start_timeout_s
    try:
        while not server.started:
            if not thread.is_alive():
                raise RuntimeError("uvicorn stopped during start-up (see its log)")
            if time.monotonic() > deadline:
                raise RuntimeError(f"uvicorn did not start within {start_timeout_s} s")
            time.sleep(0.02)
        yield f"http://{host}:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)
        sock.close()
