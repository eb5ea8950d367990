"""A misbehaving LLM endpoint on 127.0.0.1, for the ``llm`` fault (:mod:`beltgrasp.experiments.faults`).

``down`` is a port that refuses connections; ``slow`` answers a valid chat completion, but only after
the client's timeout; ``garbage`` answers at once with bytes that are not JSON. The pre-screen is
pointed at it with a short timeout and no disk cache, so every object's request meets the fault and
the offline pre-screen must take over (:class:`beltgrasp.matching.prescreen_llm.LLMPreScreener`).
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from beltgrasp.experiments.faults import LLM_MODES

CLIENT_TIMEOUT_S = 0.5
"""The pre-screen's request timeout under the ``llm`` fault: short, so a soak does not idle."""


def _free_port() -> int:
    """A port nothing listens on (bound, then released: connecting to it is refused)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def misbehaving_endpoint(mode: str) -> Iterator[str]:
    """Serve an LLM endpoint that misbehaves as ``mode`` for the duration; yields its base URL.

    Raises:
        ValueError: ``mode`` is not one of :data:`~beltgrasp.experiments.faults.LLM_MODES`.
    """
    if mode not in LLM_MODES:
        raise ValueError(f"LLM fault mode must be one of {', '.join(LLM_MODES)}, got {mode!r}")
    if mode == "down":
        yield f"http://127.0.0.1:{_free_port()}/v1"
        return

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:
            self.rfile.read(int(self.headers.get("Content-Length") or 0))
            if mode == "slow":
                time.sleep(CLIENT_TIMEOUT_S + 0.5)
                body = json.dumps({"choices": [{"message": {"content": "1. 002_master_chef_can"}}]})
                payload = body.encode()
            else:
                payload = b"\x00<html>502 upstream garbage \xff\xfe"
            try:
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)
            except OSError:  # the client gave up first (the timeout): nothing to answer
                pass

        def log_message(self, format: str, *args: Any) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/v1"
    finally:
        server.shutdown()
        server.server_close()


def pipeline_overrides(url: str) -> dict[str, Any]:
    """The ``[pipeline.prescreen]`` settings that send every object's request to ``url``."""
    return {
        "prescreen": {
            "kind": "llm",
            "llm": {"url": url, "timeout_s": CLIENT_TIMEOUT_S, "disk_cache": False, "api_key_env": ""},
        }
    }
