"""Running the app under uvicorn: in the foreground (``rlocs serve``) or on a background
thread (tests, notebooks)."""

from __future__ import annotations

import threading
import time
from types import TracebackType

import uvicorn
from fastapi import FastAPI

from rlocs_core.service.app import create_app
from rlocs_core.service.loading import Service
from rlocs_core.service.settings import ServiceSettings

# uvicorn's own bound on open connections (it answers 503 past it, before our guard): far
# above the pool's capacity, so that the designed 503s with Retry-After come first.
CONNECTIONS_BEYOND_CAPACITY = 256


def uvicorn_config(app: FastAPI, settings: ServiceSettings,
                   log_level: str = "info") -> uvicorn.Config:
    capacity = settings.workers + settings.queue_limit
    return uvicorn.Config(app, host=settings.host, port=settings.port, log_level=log_level,
                          limit_concurrency=capacity + CONNECTIONS_BEYOND_CAPACITY,
                          timeout_graceful_shutdown=30)


class BackgroundServer:
    """``with BackgroundServer(service) as url:`` serves a loaded service on a thread (port 0
    in its settings picks a free one) and stops it, and its pool, on exit."""

    def __init__(self, service: Service, timeout_s: float = 30.0):
        app = create_app(service)
        self.server = uvicorn.Server(uvicorn_config(app, service.settings, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True,
                                       name="rlocs-uvicorn")
        self.timeout_s = timeout_s

    def __enter__(self) -> str:
        self.thread.start()
        deadline = time.monotonic() + self.timeout_s
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the background uvicorn server did not start")
            time.sleep(0.02)
        host, port = self.server.servers[0].sockets[0].getsockname()[:2]
        return f"http://{host}:{port}"

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.server.should_exit = True
        self.thread.join(self.timeout_s)
