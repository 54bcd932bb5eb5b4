"""Shared fixtures: paths of the repository and of ../shared, which may be absent.

When ../shared is there, a run that skipped a Strecha test fails: the accuracy tests must
not go quiet on a machine that has their data. ``RLOCS_SHARED`` points elsewhere.

``make test`` runs the suite on pytest-xdist workers, one per core (``-n auto``), and each
worker's libraries on one thread (``WORKER_ENVIRONMENT``): a worker per core keeps the cores
busy where one process left one idle between its threaded parts, and more threads than
cores only spin (docs/benchmarks.md, "Test suite"). A plain ``pytest`` run, one process,
leaves the libraries their own thread counts (one per core). The maps of the synthetic
street and the Strecha feature cache are built once per run, whatever the number of workers
(``built_once``).
"""

import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

# What a pytest-xdist worker sets, before the test modules import numpy, torch and OpenCV,
# which read these when they load; its subprocesses inherit them. An explicit setting in the
# environment wins. One thread each; where a test asks for more (library_threads), OpenMP
# threads that wait sleep instead of spinning: on 2 busy cores the retrieval training's
# fixture at 2 threads took 62-86 s spinning, 21-28 s sleeping (docs/benchmarks.md).
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                      "OPENBLAS_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1",
                      "OMP_WAIT_POLICY": "PASSIVE"}


def on_xdist_worker(config: pytest.Config) -> bool:
    """Whether this is a pytest-xdist worker (the PYTEST_XDIST_WORKER variable is no sign:
    a worker's subprocesses inherit it, a pytest run among them)."""
    return hasattr(config, "workerinput")


def pytest_configure(config: pytest.Config) -> None:
    """One library thread on a pytest-xdist worker (``WORKER_ENVIRONMENT``)."""
    if on_xdist_worker(config):
        for name, value in WORKER_ENVIRONMENT.items():
            os.environ.setdefault(name, value)


# The suite fetches no weights (rlocs_core/registry/weights.py): a test that found none
# would otherwise download ALIKED into the user's torch hub cache, and the maps of later
# tests would change with the network. tests/test_weights_fetch.py fetches from loopback.
os.environ.setdefault("RLOCS_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RLOCS_SHARED", REPO.parent / "shared"))
STRECHA = SHARED / "datasets" / "strecha"
DEFAULT_RECIPE = REPO / "recipes" / "default.yaml"
STRECHA_SKIP = "the Strecha scenes come with ../shared"

_skipped_strecha: list[str] = []
_FAILED_FOR_STRECHA = pytest.StashKey[bool]()


def strecha_scene(name: str) -> Path:
    """The path of a Strecha scene; skips the test where it is absent."""
    scene = STRECHA / name
    if not scene.is_dir():
        pytest.skip(f"{scene} is absent: {STRECHA_SKIP} (see README)")
    return scene


def whole_dataset_truth(scene: Path, path: Path, drop: tuple[str, ...] = ()) -> Path:
    """``path``: one trajectories file for a whole Strecha scene, as datasets often ship:
    the query poses (less those of the images named in ``drop``), then the mapping ones."""
    records = (scene / "query" / "sensors" / "records_camera.txt").read_text().splitlines()
    dropped = {tuple(part.strip() for part in line.split(",")[:2])
               for line in records if line.split(",")[-1].strip() in drop}
    query = (scene / "ground_truth" / "trajectories.txt").read_text().splitlines()
    mapping = (scene / "mapping" / "sensors" / "trajectories.txt").read_text().splitlines()
    kept = [line for line in query
            if tuple(part.strip() for part in line.split(",")[:2]) not in dropped]
    path.write_text("\n".join(kept + [line for line in mapping if not line.startswith("#")])
                    + "\n")
    return path


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Note the tests skipped for want of Strecha scenes."""
    if report.skipped and isinstance(report.longrepr, tuple) and (
            STRECHA_SKIP in str(report.longrepr[2])):
        _skipped_strecha.append(report.nodeid)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail a passing run that skipped Strecha tests although ../shared is present."""
    if _skipped_strecha and SHARED.is_dir() and exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        session.config.stash[_FAILED_FOR_STRECHA] = True


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    """Say why such a run failed."""
    if config.stash.get(_FAILED_FOR_STRECHA, False):
        terminalreporter.section("Strecha tests skipped", red=True)
        terminalreporter.write_line(
            f"{SHARED} is present, but {len(_skipped_strecha)} Strecha test(s) were skipped: "
            f"put the scenes in {STRECHA}, or point RLOCS_SHARED elsewhere")


# Under pytest-xdist (``--dist loadgroup``) the tests of one group run on one worker. Every
# test that uses a module- or class-scoped fixture is grouped with its module, so the fixture
# is built once instead of once per worker (``_shares_a_module_fixture``; a module split over
# both workers built each of its fixtures twice: 60-70 s of the suite on 2026-12-25). These
# are grouped by name too: modules whose tests share costly state without such a fixture,
# and the two Strecha runs that extract the same ALIKED features (one extracts, the other
# reads ``strecha_cache``). Other tests go to whichever worker is free.
XDIST_GROUPS = {
    "tests/test_ray.py": "ray",  # a local Ray cluster
    "tests/test_strecha_learned.py::test_learned_recipe_localizes_every_query[aliked]":
        "strecha-aliked",
    "tests/test_strecha_learned.py::test_learned_recipe_localizes_every_query"
    "[aliked-lightglue]": "strecha-aliked",
}
_MODULE_SCOPES = ("module", "class", "package")


def _shares_a_module_fixture(item: pytest.Item) -> bool:
    fixtures = getattr(item, "_fixtureinfo", None)
    return fixtures is not None and any(
        definitions[-1].scope in _MODULE_SCOPES
        for definitions in fixtures.name2fixturedefs.values())


def _xdist_group(item: pytest.Item) -> str | None:
    module = item.nodeid.split("::")[0]
    group = XDIST_GROUPS.get(item.nodeid, XDIST_GROUPS.get(module))
    return group if group is not None or not _shares_a_module_fixture(item) else module


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark each test with its pytest-xdist group (``_xdist_group``). On a worker, put the
    files that have ``slow`` tests first, each file's tests still together and in their
    order (module fixtures are built once): the workers take work in this order, so the
    long tests start early instead of leaving one worker idle at the end."""
    for item in items:
        group = _xdist_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
    if on_xdist_worker(config):
        slow_files = {item.path for item in items if item.get_closest_marker("slow")}
        items.sort(key=lambda item: item.path not in slow_files)  # stable


def built_once(request: pytest.FixtureRequest, name: str, leaf: str,
               build: Callable[[Path], object]) -> Path:
    """``.../name/leaf``, where ``build`` ran once in this test run: in one process,
    or, under pytest-xdist, by the first worker to ask, in the run's temporary directory that
    all workers share; the others wait for it on a lock file. What a build left half done
    (it raised) is removed and built again by the next to ask."""
    tmp_path_factory: pytest.TempPathFactory = request.getfixturevalue("tmp_path_factory")
    if not on_xdist_worker(request.config):
        path = tmp_path_factory.mktemp(name) / leaf
        build(path)
        return path
    from filelock import FileLock  # torch's dependency

    root = tmp_path_factory.getbasetemp().parent  # the run's: each worker's is beneath it
    path, done = root / name / leaf, root / name / ".built"
    with FileLock(root / f"{name}.lock"):
        if not done.is_file():
            shutil.rmtree(path.parent, ignore_errors=True)
            path.parent.mkdir()
            build(path)
            done.touch()
    return path


@pytest.fixture(scope="session")
def strecha_cache(request) -> Path:
    """One feature cache for the end-to-end runs on the Strecha scenes, shared by all
    workers (each entry is written to a temporary file and renamed into place). Entries are
    keyed by the image and by everything its features depend on, so the runs with the same
    local feature (the default recipe's SIFT, ALIKED with and without LightGlue) extract
    once where they do not run at the same time."""
    return built_once(request, "strecha-cache", "cache", Path.mkdir)


@pytest.fixture(scope="session")
def small_scene(request) -> Path:
    """A small synthetic street, rendered once per test run."""
    from rlocs_core.synthetic import SMALL_STREET, generate_scene

    return built_once(request, "synthetic", "scene", lambda root: generate_scene(
        root, SMALL_STREET))


@pytest.fixture(scope="session")
def small_walk(request) -> Path:
    """``small_scene``'s street walked past its first leg's mapping images: 8 frames 0.5 m
    apart, by day, at night and seen by a two-camera rig (``synthetic.walk``)."""
    from rlocs_core.synthetic import SMALL_STREET
    from rlocs_core.synthetic.walk import WalkConfig, generate_walk

    return built_once(request, "walk", "walk", lambda root: generate_walk(
        root, SMALL_STREET, WalkConfig(num_frames=8, step_m=0.5)))


@pytest.fixture(scope="session")
def small_map(small_scene, request) -> Path:
    """The default recipe's map of ``small_scene``."""
    from rlocs_core.mapping import build_map
    from rlocs_core.registry.recipes import load_recipe

    return built_once(request, "map", "map", lambda out: build_map(
        load_recipe(DEFAULT_RECIPE), small_scene / "mapping", out, None, show_progress=False))


# Smaller ALIKED inputs for the learned step on 2 CPU cores: the small street is 320x240
# anyway, a Strecha query (1536x1024) is extracted at 640 px instead of 1024.
LEARNED_CPU = ["localization.escalation.learned.local_feature.params.max_keypoints=1024",
               "localization.escalation.learned.local_feature.params.max_size=640"]


@pytest.fixture(scope="session")
def learned_small_map(small_scene, request) -> Path:
    """The default recipe's map of ``small_scene`` with the learned step's ALIKED part
    (``LEARNED_CPU``), built with ../shared/weights."""
    from rlocs_core.mapping import build_map
    from rlocs_core.registry.recipes import load_recipe

    if not (SHARED / "weights" / "aliked").is_dir():
        pytest.skip("../shared/weights is absent: ALIKED's weights come with ../shared")

    def build(out: Path) -> None:
        with pytest.MonkeyPatch.context() as patch:
            patch.setenv("RLOCS_WEIGHTS", str(SHARED / "weights"))
            build_map(load_recipe(DEFAULT_RECIPE, LEARNED_CPU), small_scene / "mapping", out,
                      None, show_progress=False)

    return built_once(request, "learned-map", "map", build)


CHROMIUM = Path(os.environ.get("RLOCS_CHROMIUM", "/usr/bin/chromium"))
# Flags for a closed network: without the background-networking ones Chromium keeps
# trying to reach Google's hosts and floods the log with refused connections.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


@pytest.fixture
def browser_page():
    """A Playwright page in headless Debian Chromium; ``page.console_errors`` collects the
    console's errors and uncaught exceptions. Skips where Chromium is absent."""
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} is absent: `make browser` installs Debian's chromium "
                    "(or set RLOCS_CHROMIUM)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                             args=CHROMIUM_ARGS)
        page = browser.new_page()
        page.console_errors = []
        page.on("console", lambda message: message.type == "error"
                and page.console_errors.append(message.text))
        page.on("pageerror", lambda error: page.console_errors.append(str(error)))
        yield page
        browser.close()


@contextmanager
def library_threads(count: int) -> Iterator[None]:
    """``count`` threads for BLAS, OpenMP, torch and OpenCV within the block: one, as a Ray
    actor of one CPU computes, or the libraries' default of one per core, whatever the
    environment says. One also for tests of small networks, whatever
    the environment says: idle threads spinning on a busy 2-core machine made them 10x
    slower, and their results do not depend on the thread count."""
    import cv2
    import torch
    from threadpoolctl import threadpool_limits

    torch_threads, cv2_threads = torch.get_num_threads(), cv2.getNumThreads()
    with threadpool_limits(count):
        torch.set_num_threads(count)
        cv2.setNumThreads(count)
        try:
            yield
        finally:
            torch.set_num_threads(torch_threads)
            cv2.setNumThreads(cv2_threads)


@pytest.fixture
def single_threaded() -> Iterator[None]:
    """``library_threads(1)`` around a test (``pytest.mark.usefixtures``)."""
    with library_threads(1):
        yield
