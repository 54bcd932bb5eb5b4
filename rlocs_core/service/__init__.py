"""``rlocs serve``: a map behind an HTTP API (FastAPI + uvicorn) and a small upload page.

``settings`` (limits, auth), ``camera_fields`` and ``upload`` (request validation),
``pool`` (bounded worker pool of localizers), ``guard`` (checks before the body is
read), ``schemas`` (response models), ``errors`` (JSON errors), ``app`` (the routes),
``page`` (``/``), ``server`` and ``command`` (running it). See docs/service.md.

Nothing is imported here: ``rlocs --help`` reads ``settings`` (pydantic only) for the
defaults it shows, and should not wait for FastAPI and the localizer.
"""
