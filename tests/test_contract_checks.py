"""The contract checks themselves: they fail on broken plugins (also under ``python -O``),
plugins declare how the suite builds them, and a run with ../shared but without its
Strecha tests fails."""

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict

import rlocs_core.testing.contracts as contracts
from rlocs_core.features import Features
from rlocs_core.interfaces import LocalFeature, Matcher
from rlocs_core.testing import (
    ContractError,
    ContractWarning,
    check_local_feature,
    contract_instance,
)
from rlocs_plugins.sift import OpenCVSift

from .conftest import REPO

OPENCV_CONVENTION = textwrap.dedent("""
    from rlocs_core.features import Features
    from rlocs_plugins.sift import OpenCVSift

    class OpenCVConventionSift(OpenCVSift):
        '''SIFT as OpenCV reports it: the centre of the top-left pixel at (0, 0).'''

        def extract(self, image):
            features = super().extract(image)
            return Features(features.keypoints - 0.5, features.scores, features.descriptors)
""")


def opencv_convention_sift() -> OpenCVSift:
    namespace: dict = {}
    exec(OPENCV_CONVENTION, namespace)
    return namespace["OpenCVConventionSift"]()


def test_sift_keeps_the_colmap_pixel_convention():
    check_local_feature(OpenCVSift())


def test_an_opencv_convention_extractor_fails_the_pixel_check():
    """Its keypoints all lie in the image, which the old check took for the convention."""
    with pytest.raises(ContractError, match=r"S - x \+1\.00 px.*COLMAP pixel convention"):
        check_local_feature(opencv_convention_sift())


class _FixedPoints(LocalFeature):
    """Keypoints that ignore the image: they do not follow a flip, as a trained network's
    often do not either."""

    name = "fixed_points"

    def extract(self, image):
        height, width = image.shape[:2]
        rng = np.random.default_rng(0)
        keypoints = (rng.random((100, 2)) * [width, height]).astype(np.float32)
        return Features(keypoints, np.ones(100, np.float32), rng.random((100, 8), np.float32))


def test_a_detector_that_does_not_follow_a_flip_leaves_the_convention_unchecked():
    with pytest.warns(ContractWarning) as record:
        check_local_feature(_FixedPoints())
    messages = [str(warning.message) for warning in record]
    for axis in "xy":
        assert any(f"pixel convention in {axis} is unchecked: only" in m for m in messages)


def test_contract_failures_survive_python_dash_o():
    script = OPENCV_CONVENTION + textwrap.dedent("""
        assert False, "asserts are stripped under -O, so this line passes"
        from rlocs_core.testing import ContractError, check_local_feature
        try:
            check_local_feature(OpenCVConventionSift())
        except ContractError as error:
            print("ContractError:", error)
    """)
    result = subprocess.run([sys.executable, "-O", "-c", script], capture_output=True,
                            text=True, cwd=REPO, check=True)
    assert "ContractError: flipping the image in x" in result.stdout, result.stderr


def test_contracts_use_no_assert_statement():
    tree = ast.parse(Path(contracts.__file__).read_text())
    asserts = [node.lineno for node in ast.walk(tree) if isinstance(node, ast.Assert)]
    assert asserts == [], f"bare asserts vanish under python -O: lines {asserts}"


class _WeightsParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    weights: str = ""


class _NeedsWeights(Matcher):
    """A third party's matcher that cannot be built without its weights file."""

    name = "needs_weights"
    Params = _WeightsParams

    def __init__(self, params=None):
        super().__init__(params)
        if not Path(self.params.weights).is_file():
            raise FileNotFoundError(f"weights {self.params.weights!r} not found")

    def match(self, a: Features, b: Features):
        raise NotImplementedError


class _DeclaresItsWeights(_NeedsWeights):
    name = "declares_weights"

    @classmethod
    def contract_params(cls):
        weights = os.environ.get("RLOCS_TEST_WEIGHTS")
        return {"weights": weights} if weights else "needs a weights file: set RLOCS_TEST_WEIGHTS"


def test_a_plugin_declares_its_contract_configuration(tmp_path, monkeypatch):
    monkeypatch.delenv("RLOCS_TEST_WEIGHTS", raising=False)
    assert contract_instance(_DeclaresItsWeights) == ("needs a weights file: set "
                                                      "RLOCS_TEST_WEIGHTS")
    weights = tmp_path / "weights.bin"
    weights.write_bytes(np.zeros(4).tobytes())
    monkeypatch.setenv("RLOCS_TEST_WEIGHTS", str(weights))
    plugin = contract_instance(_DeclaresItsWeights)
    assert isinstance(plugin, _DeclaresItsWeights) and plugin.params.weights == str(weights)
    with pytest.raises(ContractError, match="cannot be built with contract_params"):
        contract_instance(_NeedsWeights)


@pytest.mark.parametrize(("shared", "returncode"), [("present", 1), ("absent", 0)])
def test_skipped_strecha_tests_fail_the_run_only_when_shared_is_present(
    tmp_path, shared, returncode
):
    root = tmp_path / "shared"
    if shared == "present":
        root.mkdir()
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
         "tests/test_strecha.py"],
        capture_output=True, text=True, cwd=REPO, env={**os.environ, "RLOCS_SHARED": str(root)},
    )
    assert result.returncode == returncode, result.stdout + result.stderr
    assert "3 skipped" in result.stdout and "SKIPPED [1]" in result.stdout
    assert ("Strecha test(s) were skipped" in result.stdout) is (shared == "present")
