"""Who gets in: 503 with Retry-After past the queue limit (made deterministic by holding the
only worker at a gate), the bearer token on and off, and `rlocs serve`'s start-up errors."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
import pytest

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError
from rlocs_core.localization import Localizer, QueryResult
from rlocs_core.service.settings import read_token

from .test_service_api import day_queries, start_service, upload

TOKEN = "s3cret-token_for-tests"


def _wait_for(condition: Callable[[], bool], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "the service never reached the expected state"
        time.sleep(0.02)


def _gated_localizer(gate: threading.Event) -> type[Localizer]:
    """The real localizer, made to wait at ``gate`` before each query."""

    class GatedLocalizer(Localizer):
        def localize(self, *args: Any, **kwargs: Any) -> QueryResult:
            gate.wait(timeout=120)
            return super().localize(*args, **kwargs)

    return GatedLocalizer


def test_past_the_queue_limit_the_answer_is_503_with_retry_after(small_map, small_scene):
    gate = threading.Event()
    image = day_queries(small_scene)[0][0]
    answers: list[httpx.Response] = []
    with start_service(small_map, workers=1, queue_limit=1,
                       localizer_class=_gated_localizer(gate)) as url, httpx.Client(
            base_url=url, timeout=120) as client:
        health = lambda: client.get("/v1/health").json()  # noqa: E731

        def post() -> None:
            answers.append(httpx.post(f"{url}/v1/localize", timeout=120, **upload(image)))

        running = threading.Thread(target=post)
        running.start()
        _wait_for(lambda: health()["busy"] == 1)  # the worker holds it at the gate
        queued = threading.Thread(target=post)
        queued.start()
        _wait_for(lambda: health()["admitted"] == 2)  # the one place in the queue is taken
        refused = client.post("/v1/localize", **upload(image))
        assert refused.status_code == 503
        assert int(refused.headers["Retry-After"]) >= 1
        assert refused.json()["error"] == "busy"
        gate.set()
        running.join(120)
        queued.join(120)
        assert [a.status_code for a in answers] == [200, 200]
        assert all(a.json()["localized"] for a in answers)
        np.testing.assert_array_equal(answers[0].json()["qvec_wxyz"],
                                      answers[1].json()["qvec_wxyz"])
        assert health()["admitted"] == 0


def test_a_stalled_upload_gets_408_and_gives_its_place_back(small_map):
    with start_service(small_map, upload_timeout_s=0.5) as url:
        host, port = url.removeprefix("http://").split(":")
        with socket.create_connection((host, int(port)), timeout=30) as connection:
            connection.sendall(b"POST /v1/localize HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                               b"Content-Type: multipart/form-data; boundary=b\r\n"
                               b"Content-Length: 100000\r\n\r\n--b\r\n")  # then nothing
            answer = _read_response(connection)
        assert answer.startswith("HTTP/1.1 408"), answer
        assert '"error":"timeout"' in answer
        assert httpx.get(f"{url}/v1/health").json()["admitted"] == 0


def _read_response(connection: socket.socket) -> str:
    """A whole HTTP response: its head and body may come in separate segments."""
    data = b""
    while b"\r\n\r\n" not in data or len(data.partition(b"\r\n\r\n")[2]) < _length(data):
        chunk = connection.recv(65536)
        if not chunk:  # the server closed the connection
            break
        data += chunk
    return data.decode()


def _length(data: bytes) -> int:
    for line in data.partition(b"\r\n\r\n")[0].split(b"\r\n"):
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            return int(value)
    return 0


@pytest.fixture(scope="module")
def guarded(small_map, tmp_path_factory) -> str:
    token_file = tmp_path_factory.mktemp("token") / "token"
    token_file.write_text(f"{TOKEN}\n")
    with start_service(small_map, token=read_token(token_file)) as url:
        yield url


@pytest.mark.parametrize(("headers", "status"), [
    ({}, 401),
    ({"Authorization": "Bearer wrong-token"}, 401),
    ({"Authorization": f"Bearer {TOKEN}x"}, 401),
    ({"Authorization": f"Basic {TOKEN}"}, 401),
    ({"Authorization": f"Bearer {TOKEN}"}, 200),
    ({"Authorization": f"bearer {TOKEN}"}, 200),
], ids=["none", "wrong", "longer", "basic", "right", "lower-case-scheme"])
def test_the_map_needs_the_token(guarded, headers, status):
    response = httpx.get(f"{guarded}/v1/map", headers=headers)
    assert response.status_code == status
    if status == 401:
        assert response.json()["error"] == "unauthorized"
        assert response.headers["WWW-Authenticate"].startswith("Bearer")


def test_localize_checks_the_token_before_reading_the_body(guarded, small_scene):
    image = day_queries(small_scene)[0][0]
    huge = upload(image, b"\x89PNG" + b"\x00" * (30 << 20))  # over the size limit too
    assert httpx.post(f"{guarded}/v1/localize", **huge).status_code == 401
    with_token = httpx.post(f"{guarded}/v1/localize", headers={
        "Authorization": f"Bearer {TOKEN}"}, **upload(image, b"not an image"))
    assert with_token.status_code == 415  # past the token: the image itself is refused


def test_health_openapi_and_the_page_are_open(guarded):
    for path in ("/v1/health", "/openapi.json", "/", "/static/page.js"):
        assert httpx.get(f"{guarded}{path}").status_code == 200, path


def test_without_a_token_file_nothing_is_asked(small_map):
    with start_service(small_map) as url:
        assert httpx.get(f"{url}/v1/map").status_code == 200


@pytest.mark.parametrize(("content", "words"), [
    (None, "does not exist"), ("\n", "is empty"), ("two words", "spaces"),
    ("caf\u00e9", "non-ASCII"),
])
def test_a_bad_token_file_is_refused(tmp_path, content, words):
    path = tmp_path / "token"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=words):
        read_token(path)


@pytest.mark.parametrize(("arguments", "words"), [
    (["--token-file", "/nonexistent/token"], "does not exist"),
    (["--workers", "0"], "workers"),
    (["--queue-limit", "-1"], "queue_limit"),
])
def test_serve_refuses_bad_options_with_exit_2(small_map, capsys, arguments, words):
    assert main(["serve", str(small_map), *arguments]) == 2
    assert words in capsys.readouterr().err


def test_serve_refuses_what_is_not_a_map(tmp_path, capsys):
    assert main(["serve", str(tmp_path), "--recipe", "default"]) == 2
    assert "not an rlocs map" in capsys.readouterr().err
