"""The short load and fault test: `rlocs serve` on the small synthetic map as a subprocess,
10 clients for 4 s with good and bad uploads (benchmarks/load_test.py's core): no 5xx but
the designed 503s, every bad upload its 4xx, every good answer within (0.25 m, 2°)."""

from __future__ import annotations

import asyncio

import pytest

from benchmarks.load_test import EXPECTED, ServeProcess, make_cases, run_load, summarise


@pytest.mark.slow
def test_ten_clients_for_four_seconds(small_map, small_scene):
    cases = make_cases(small_scene / "query_day",
                       small_scene / "ground_truth" / "query_day" / "trajectories.txt",
                       max_image_bytes=4 << 20)
    with ServeProcess(small_map, workers=2, queue_limit=4) as server:
        load = asyncio.run(run_load(server.url, cases, clients=10, seconds=4,
                                    server_pid=server.process.pid))
        assert server.process.poll() is None, server.log_tail()
        assert server.stop() == 0  # Ctrl-C: a clean stop
    result = summarise(load, 4)
    assert result["server_errors"] == 0, result["undesigned"]
    assert result["all_designed"], result["undesigned"]
    assert result["good_answers"] >= 1
    assert result["good_answers_correct"] == result["good_answers"]
    for kind, statuses in result["statuses"].items():
        assert set(statuses) <= {str(EXPECTED[kind]), "503"}, (kind, statuses)
    assert result["peak_rss_mib"] > 0
