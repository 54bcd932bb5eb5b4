"""Attacks on a real `rlocs serve`, each while `/v1/health` and a real localize are timed:
idle sockets past an early answer, JPEGs of thousands of scans, images of a pixel or two
on a side, and parallel 20 MB uploads whose headers are long to walk. Passes when, during
every attack, `/v1/health` answers within 100 ms (and with 200) and a real query within
twice its unloaded time. Prints a table and writes JSON.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/service_attacks.py [--map DIR --query DIR]
        [--json PATH]

Without `--map`, the synthetic street of the tests is rendered and mapped with the default
recipe into `--work` (once; reused after). The server runs with 1 worker and a queue limit
of 5, so that the real query has a place beside 5 uploads (uvicorn's connection limit is
then 6 + 256 = 262). `/v1/health` is probed every 50 ms from a process of its own.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import platform
import socket
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import date
from pathlib import Path
from typing import Any

import httpx
from load_test import ServeProcess

from rlocs_core import __version__
from rlocs_core.execution.outputs import write_json
from rlocs_core.io.sessions import SessionImage, read_session
from rlocs_core.mapping import build_map
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.synthetic import SMALL_STREET, generate_scene
from rlocs_core.testing.hostile_images import many_scan_jpeg, png_of_size

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
HEALTH_LIMIT_S = 0.1
LOCALIZE_FACTOR = 2.0
IDLE_SOCKETS = 300  # more than uvicorn's connection limit (262 here)
MAX_IMAGE_BYTES = 20 << 20  # the service's default
PROBE_EVERY_S = 0.05
UNLOADED_RUNS = 5
QUEUE_LIMIT = 5  # a place for the real query beside the 5 parallel uploads
_CONTEXT = multiprocessing.get_context("spawn")


def street_map(work: Path) -> tuple[Path, Path]:
    """The tests' synthetic street and its default-recipe map, made once in ``work``."""
    scene, map_dir = work / "scene", work / "map"
    if not (scene / "query_day").is_dir():
        generate_scene(scene, SMALL_STREET)
    if not map_dir.is_dir():
        build_map(load_recipe(REPO / "recipes" / "default.yaml"), scene / "mapping",
                  map_dir, None, show_progress=False)
    return map_dir, scene / "query_day"


def camera_fields(image: SessionImage) -> dict[str, str]:
    camera = image.camera
    return {"model": camera.model, "width": str(camera.width), "height": str(camera.height),
            "params": ", ".join(repr(v) for v in camera.params), "name": image.name}


Upload = tuple[bytes, str]  # a multipart body, made once, and its content type


def multipart(data: bytes, fields: dict[str, str]) -> Upload:
    """The body posting ``data`` as ``image`` with ``fields``: encoded once, so that the
    client spends no time on it during an attack."""
    request = httpx.Request("POST", "http://127.0.0.1/", data=fields,
                            files={"image": ("upload", data, "application/octet-stream")})
    return request.read(), request.headers["content-type"]


def post_image(url: str, upload: Upload) -> tuple[int, float]:
    """Status and seconds of one upload, on its own connection."""
    body, content_type = upload
    start = time.perf_counter()
    try:
        response = httpx.post(f"{url}/v1/localize", content=body, timeout=300,
                              headers={"content-type": content_type})
        status: int = response.status_code
    except httpx.HTTPError:
        status = 0
    return status, time.perf_counter() - start


def _probe(url: str, stop: Any, samples: Any) -> None:
    """The probe's process: GET /v1/health every 50 ms until ``stop``; (status, seconds)
    of each, sent back at the end."""
    found = []
    with httpx.Client(base_url=url, timeout=30) as client:
        samples.send("ready")
        while not stop.wait(PROBE_EVERY_S):
            start = time.perf_counter()
            try:
                status = client.get("/v1/health").status_code
            except httpx.HTTPError:
                status = 0
            found.append((status, time.perf_counter() - start))
    samples.send(found)


class HealthProbe:
    """``GET /v1/health`` every 50 ms from a process of its own, so that the attacks'
    clients in this one (their GIL) do not delay it: each answer's status and seconds."""

    def __init__(self, url: str) -> None:
        self._stop = _CONTEXT.Event()
        self._samples, child = _CONTEXT.Pipe(duplex=False)
        self._process = _CONTEXT.Process(target=_probe, args=(url, self._stop, child),
                                         daemon=True)
        self.samples: list[tuple[int, float]] = []

    def __enter__(self) -> HealthProbe:
        self._process.start()
        self._samples.recv()  # its imports done, before the attack starts
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.samples = self._samples.recv()
        self._process.join()

    def summary(self) -> dict[str, Any]:
        seconds = [s for _, s in self.samples]
        return {"samples": len(seconds), "max_s": max(seconds, default=None),
                "median_s": statistics.median(seconds) if seconds else None,
                "statuses": dict(Counter(str(status) for status, _ in self.samples))}


def idle_sockets(url: str) -> dict[str, Any]:
    """Connections that declare a 1e9-byte upload, read the early 413, send one byte and
    fall silent: how many the server closed within 2 s of the last one's answer."""
    host, port = url.removeprefix("http://").split(":")
    head = (b"POST /v1/localize HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Length: 1000000000\r\n\r\n")
    held, answers = [], Counter()
    for _ in range(IDLE_SOCKETS):
        connection = socket.create_connection((host, int(port)), timeout=10)
        connection.sendall(head)
        try:
            answers[connection.recv(65536).split(b" ", 2)[1].decode()] += 1
            connection.sendall(b"x")
        except (OSError, IndexError):
            answers["closed"] += 1
        held.append(connection)
    time.sleep(2.0)
    closed = sum(_closed(connection) for connection in held)
    for connection in held:
        connection.close()
    return {"sockets": IDLE_SOCKETS, "answers": dict(answers), "closed_by_server": closed}


def _closed(connection: socket.socket) -> bool:
    """Whether the server closed it: what it sent is read to its end, without waiting."""
    connection.setblocking(False)
    try:
        while connection.recv(65536):
            pass
    except BlockingIOError:  # open, nothing more to read
        return False
    except OSError:
        pass
    return True


def parallel_uploads(url: str, uploads: list[Upload]) -> dict[str, Any]:
    """All ``uploads`` at once: their statuses and longest time."""
    with ThreadPoolExecutor(len(uploads)) as threads:
        results = list(threads.map(lambda upload: post_image(url, upload), uploads))
    return {"uploads": len(uploads), "statuses": dict(Counter(str(s) for s, _ in results)),
            "max_s": max(seconds for _, seconds in results)}


def attacks(query: SessionImage) -> dict[str, Callable[[str], dict[str, Any]]]:
    """Each attack by name: a function of the server's URL."""
    fields = camera_fields(query)
    scans = multipart(many_scan_jpeg(6300, 11_000), fields)
    tiny = [multipart(png_of_size(*size), {}) for size in ((1, 1), (60_000, 1), (2, 30_000))]
    fill = multipart(b"\xff\xd8" + b"\xff" * (MAX_IMAGE_BYTES - 1024), fields)
    stuffed = multipart(b"\xff\xd8\xff\xc0\x00\x11\x08\x01\x00\x01\x00\x03" + b"\x00" * 9
                        + b"\xff\xda" + b"\xff\x00" * ((MAX_IMAGE_BYTES - 1024) // 2)
                        + b"\xff\xd9", fields)
    return {
        "idle sockets past an early answer": idle_sockets,
        f"2 JPEGs of 11,000 scans ({len(scans[0]) // 1024} KiB, 6300x6300)":
            lambda url: parallel_uploads(url, [scans] * 2),
        "images of 1x1, 60000x1, 2x30000 px": lambda url: parallel_uploads(url, tiny),
        "5 uploads of 20 MB: fill bytes (3), a stuffed scan (2)":
            lambda url: parallel_uploads(url, [fill] * 3 + [stuffed] * 2),
    }


def localize_seconds(url: str, query: Upload) -> float | None:
    """Seconds to localize the real query; None where it was not answered with 200."""
    status, seconds = post_image(url, query)
    return seconds if status == 200 else None


def under_attack(url: str, attack: Callable[[str], dict[str, Any]],
                 query: Upload) -> dict[str, Any]:
    """The attack on a thread, /v1/health probed meanwhile, a real query sent while it
    runs; then the attack's own figures."""
    with HealthProbe(url) as probe, ThreadPoolExecutor(1) as thread:
        running = thread.submit(attack, url)
        time.sleep(0.3)  # the attack under way
        localize = localize_seconds(url, query)
        outcome = running.result()
    return {**outcome, "health": probe.summary(), "localize_s": localize}


def run(map_dir: Path, query_dir: Path) -> dict[str, Any]:
    image = read_session(query_dir, require_poses=False).images[0]
    plan, query = attacks(image), multipart(image.path.read_bytes(), camera_fields(image))
    with ServeProcess(map_dir, workers=1, queue_limit=QUEUE_LIMIT,
                      max_image_bytes=MAX_IMAGE_BYTES, options=("--job-timeout", "30")) as server:
        localize_seconds(server.url, query)  # warm-up: the first query builds caches
        with HealthProbe(server.url) as probe:
            unloaded = statistics.median(localize_seconds(server.url, query) or math.inf
                                         for _ in range(UNLOADED_RUNS))
        results = {"unloaded": {"health": probe.summary(), "localize_s": unloaded}}
        for name, attack in plan.items():
            print(f"{name} ...", flush=True)
            results[name] = under_attack(server.url, attack, query)
        alive = server.process.poll() is None
    return {"unloaded_localize_s": unloaded, "phases": results, "server_alive": alive}


def passed(phase: dict[str, Any], unloaded_s: float) -> bool:
    health = phase["health"]
    return (health["max_s"] is not None and health["max_s"] <= HEALTH_LIMIT_S
            and set(health["statuses"]) == {"200"}
            and phase["localize_s"] is not None
            and phase["localize_s"] <= LOCALIZE_FACTOR * unloaded_s)


def print_table(result: dict[str, Any]) -> None:
    unloaded = result["unloaded_localize_s"]
    print(f"\n{'phase':<58}{'health max':>11}{'health 200s':>12}{'localize':>10}  answers")
    for name, phase in result["phases"].items():
        health = phase["health"]
        answers = phase.get("statuses") or phase.get("answers") or {}
        closed = (f", closed {phase['closed_by_server']}/{phase['sockets']}"
                  if "sockets" in phase else "")
        print(f"{name:<58}{(health['max_s'] or math.nan) * 1000:>9.0f}ms"
              f"{health['statuses'].get('200', 0):>6}/{health['samples']:<5}"
              f"{phase['localize_s'] or math.nan:>9.2f}s  {answers}{closed}"
              + ("" if name == "unloaded" or passed(phase, unloaded) else "  FAIL"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", type=Path, help="a map made by `rlocs map`")
    parser.add_argument("--query", type=Path, help="a query session of it (its first image)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/rlocs-service-attacks"))
    parser.add_argument("--json", type=Path, default=RESULTS / "service_attacks.json")
    args = parser.parse_args()
    map_dir, query_dir = (args.map, args.query) if args.map else street_map(args.work)
    load_before = os.getloadavg()[0]
    result = run(map_dir, query_dir)
    # The machine may be shared: its 1-minute load average says how much.
    result["load_average_before_after"] = [load_before, os.getloadavg()[0]]
    ok = result["server_alive"] and all(
        passed(phase, result["unloaded_localize_s"])
        for name, phase in result["phases"].items() if name != "unloaded")
    result.update(date=date.today().isoformat(), rlocs_version=__version__, passed=ok,
                  machine=platform.platform(), command=" ".join(sys.argv),
                  limits={"health_s": HEALTH_LIMIT_S, "localize_factor": LOCALIZE_FACTOR})
    print_table(result)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.json, result)
    print("machine load average (1 min) before/after: "
          + " / ".join(f"{v:.1f}" for v in result["load_average_before_after"]))
    print(f"{'passed' if ok else 'FAILED'}; results in {args.json}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
