"""``rlocs serve``: a map behind an HTTP API (FastAPI + uvicorn) and a small upload page.

``settings`` (limits, auth), ``camera_fields`` and ``upload`` (request validation),
``pool`` (bounded worker pool of localizers), ``guard`` (checks before the body is
read), ``schemas`` (response models), ``errors`` (JSON errors), ``app`` (the routes),
``page`` (``/``), ``server`` and ``command`` (running it). See docs/service.md.
"""

from rlocs_core.service.app import create_app, load_service
from rlocs_core.service.settings import ServiceSettings

__all__ = ["ServiceSettings", "create_app", "load_service"]
