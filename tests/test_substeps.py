"""Sub-step timings: nothing without a collector, nested names, one collector per thread."""

import threading
import time

from rlocs_core.execution.substeps import collect_substeps, substep


def test_substeps_nest_and_sum_over_repeats():
    with collect_substeps() as times:
        for _ in range(2):
            with substep("stage"), substep("inner"):
                time.sleep(0.01)
    assert list(times.seconds) == ["stage", "stage/inner"]
    assert times.seconds["stage"] >= times.seconds["stage/inner"] >= 0.02


def test_nothing_is_recorded_without_a_collector_or_after_it():
    with collect_substeps() as times:
        pass
    with substep("outside"):
        pass
    assert times.seconds == {}


def test_each_thread_collects_its_own_steps():
    seen = {}

    def work(name):
        with collect_substeps() as times, substep(name):
            time.sleep(0.01)
        seen[name] = list(times.seconds)

    threads = [threading.Thread(target=work, args=(f"t{i}",)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert seen == {"t0": ["t0"], "t1": ["t1"]}
