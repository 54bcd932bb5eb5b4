"""`rlocs train retrieval`: ArcFace training of ResNet-GeM on a tiny set of real and
synthetic scenes (landmark = scene), checkpoints and resume after a kill, training CSVs.

Depth 18 at 64 px keeps these runs to seconds on two cores (depth 50/101 are the paper's;
18/34 are accepted for such runs, docs/retrieval.md).
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError
from rlocs_core.registry.weights import load_checkpoint
from rlocs_core.retrieval.training import training as training_module
from rlocs_core.retrieval.training.data import (
    gldv2_path,
    read_training_csv,
    scenes_training_set,
    write_plain_csv,
)
from rlocs_core.retrieval.training.losses import ArcFaceHead
from rlocs_core.retrieval.training.training import STATE_FILE, TrainingConfig, train

from .conftest import REPO, library_threads, strecha_scene

TINY = TrainingConfig(depth=18, dim=32, image_size=64, iterations=24, batch_size=12, lr=1e-3,
                      seed=0, device="cpu", checkpoint_every=24)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """The three Strecha mapping sessions and a small synthetic street: 29 images, 4 scenes."""
    from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

    street = tmp_path_factory.mktemp("street") / "street"
    generate_scene(street, SyntheticSceneConfig(seed=0, width=192, height=144, num_mapping=8,
                                                num_query_day=0, num_query_night=0,
                                                supersample=1))
    strecha = [strecha_scene(name) / "mapping"
               for name in ("fountain-P11", "Herz-Jesus-P8", "entry-P10")]
    return [*strecha, street / "mapping"]


@pytest.fixture(scope="module")
def data(scenes):
    return scenes_training_set(scenes)


# The run's figures depend on how torch splits its sums, so on its thread count: with this
# seed, 2 threads pass the margin test below (0.47 measured) and 1 thread gives 0.348. Pinned, the
# test computes the same on any machine, in one process or on a pytest-xdist worker.
TRAINING_THREADS = 2


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    """A tiny checkpoint trained on the scenes; also used by the end-to-end test."""
    out = tmp_path_factory.mktemp("trained") / "run"
    with library_threads(TRAINING_THREADS):
        return out, train(TINY, data, out, show_progress=False)


def test_scene_set_has_one_landmark_per_scene(data):
    assert data.landmarks == ["Herz-Jesus-P8", "entry-P10", "fountain-P11", "street"]
    assert np.bincount(data.labels).tolist() == [6, 7, 8, 8]


def test_loss_falls_and_same_scene_descriptors_become_closer(trained):
    _, report = trained
    # Measured (2026-12-13): loss 6.84 -> 1.11 (means of the first / last 6 iterations);
    # margin (mean cosine of same-scene pairs - of other-scene pairs) 0.009 before (cosines
    # 0.97 / 0.96), 0.47 after (0.84 / 0.36). Broken loops reach 0.16 and 0.02 (below).
    assert report["last_loss"] < 0.5 * report["first_loss"]
    assert report["separation_before"]["margin"] < 0.05
    assert report["separation_after"]["margin"] > 0.35
    assert report["iterations_done"] == TINY.iterations


def test_shuffled_labels_cannot_separate_the_scenes(data, tmp_path):
    # Shuffled labels: the loss still falls (9.80 -> 5.27: it memorises 29 images), but the
    # true scenes separate only as far as the shuffle left labels together. Measured: true-
    # scene margin 0.16, against 0.47 for the real loop.
    rng = np.random.default_rng(1)
    shuffled = replace(data, labels=rng.permutation(data.labels))
    train(TINY, shuffled, tmp_path / "shuffled", show_progress=False)
    # training.json's figure uses the labels trained on; measure with the true scenes
    vectors = _vectors(tmp_path / "shuffled", data)
    assert training_module.separation_of(vectors, data.labels)["margin"] < 0.25


def test_without_optimizer_steps_the_scenes_stay_mixed(data, tmp_path, monkeypatch):
    # Only the BatchNorm statistics move. Measured: margin 0.019 after 8 iterations.
    monkeypatch.setattr(torch.optim.AdamW, "step", lambda self, closure=None: None)
    short = replace(TINY, iterations=8)
    assert train(short, data, tmp_path / "frozen", show_progress=False)[
        "separation_after"]["margin"] < 0.2


def _vectors(out, data):
    """Descriptors of the training images by the checkpoint in ``out``, as training.json's
    separation figures are computed (whole images, longer side image_size)."""
    from rlocs_core.retrieval.training.data import ImageStore
    from rlocs_core.retrieval.training.network import load_network

    network = load_network(out / "resnet_gem.pt").eval()
    store = ImageStore(data.paths, 2 * TINY.image_size, True)
    with torch.inference_mode():
        return np.stack([network(training_module.batch_tensor(
            [training_module._whole(store[i], TINY.image_size)]))[0].numpy()
            for i in range(len(data.paths))])


def test_training_resumes_after_a_kill(scenes, tmp_path):
    """SIGKILL a `rlocs train retrieval` process after its first checkpoint; a second run
    continues from it and ends where an uninterrupted run ends."""
    args = ["train", "retrieval", "--from-scenes", str(scenes[0]), str(scenes[3]),
            "--depth", "18", "--dim", "8", "--image-size", "32", "--batch-size", "4",
            "--iterations", "12", "--checkpoint-every", "4", "--device", "cpu", "--seed", "3"]
    killed = tmp_path / "killed"
    process = subprocess.Popen([sys.executable, "-m", "rlocs_core.cli.main", "--quiet", *args,
                                "--out", str(killed)], cwd=REPO,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 900  # a guard against a hang, not a timing
    while not (killed / STATE_FILE).is_file() and process.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 900 s"
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    saved = load_checkpoint(killed / STATE_FILE)
    # each checkpoint (network, head, AdamW moments: 135 MB) takes longer to write than the
    # 4 iterations between them, so the kill lands well before the run ends
    assert saved["iteration"] in (4, 8) and not (killed / "resnet_gem.pt").exists()
    assert main(["--quiet", *args, "--out", str(killed)]) == 0
    assert main(["--quiet", *args, "--out", str(tmp_path / "whole")]) == 0
    resumed, whole = (load_checkpoint(d / STATE_FILE) for d in (killed, tmp_path / "whole"))
    assert resumed["iteration"] == whole["iteration"] == 12
    assert resumed["losses"][: saved["iteration"]] == saved["losses"]
    np.testing.assert_allclose(resumed["losses"], whole["losses"], rtol=1e-4, atol=1e-5)
    for key, value in whole["network"].items():
        np.testing.assert_allclose(resumed["network"][key].float(), value.float(),
                                   rtol=1e-4, atol=1e-5, err_msg=key)


def test_resuming_with_other_settings_is_refused(trained, data):
    out, _ = trained
    with pytest.raises(InputError, match="other settings \\(dim differ\\)"):
        train(replace(TINY, dim=16), data, out, show_progress=False)


def test_arcface_applies_the_additive_angular_margin():
    head = ArcFaceHead(2, 2, scale=10.0, margin=0.3)
    with torch.no_grad():
        head.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0]]))
    angle = 0.4
    embedding = torch.tensor([[math.cos(angle), math.sin(angle)]])
    logits = head.logits(embedding, torch.tensor([0]))
    np.testing.assert_allclose(logits[0].tolist(),
                               [10 * math.cos(angle + 0.3), 10 * math.sin(angle)], rtol=1e-5)
    # past pi - m the target logit keeps falling instead of rising with cos(theta + m)
    behind = torch.tensor([[math.cos(3.0), math.sin(3.0)]])
    np.testing.assert_allclose(head.logits(behind, torch.tensor([0]))[0, 0].item(),
                               10 * (math.cos(3.0) - 0.3 * math.sin(0.3)), rtol=1e-5)


def _image(path):
    import cv2

    cv2.imwrite(str(path), np.full((40, 40, 3), 128, np.uint8))


def test_gldv2_csvs_follow_the_dataset_path_rule(tmp_path):
    for image_id in ("abc0123", "abd4567", "f00ba12"):
        path = gldv2_path(tmp_path / "images", image_id)
        path.parent.mkdir(parents=True)
        _image(path)
    assert gldv2_path(tmp_path, "abc0123") == tmp_path / "a" / "b" / "c" / "abc0123.jpg"
    train_csv = tmp_path / "train.csv"
    train_csv.write_text("id,url,landmark_id\nabc0123,http://x/1.jpg,7\n"
                         "abd4567,http://x/2.jpg,7\nf00ba12,http://x/3.jpg,12\n")
    clean_csv = tmp_path / "train_clean.csv"
    clean_csv.write_text("landmark_id,images\n7,abc0123 abd4567\n12,f00ba12\n")
    for csv_path in (train_csv, clean_csv):
        data = read_training_csv(csv_path, tmp_path / "images")
        assert data.landmarks == ["12", "7"]
        assert [p.name for p in data.paths] == ["abc0123.jpg", "abd4567.jpg", "f00ba12.jpg"]
        assert data.labels.tolist() == [1, 1, 0]
    plain = tmp_path / "plain.csv"
    write_plain_csv(data, plain)
    assert read_training_csv(plain, None).paths == data.paths


@pytest.mark.parametrize("text, expected", [
    ("image,label\na.jpg,1\n", "line 1: header 'image,label' is none of"),
    ("path,landmark_id\na.jpg,1\nb.jpg\n", "line 3: 1 fields, the header has 2"),
    ("path,landmark_id\na.jpg,1\n,2\n", "line 3: empty path"),
    ("path,landmark_id\na.jpg,1\nmissing.jpg,2\n", "line 3: image .*missing.jpg does not exist"),
    ("landmark_id,images\n1,a-b\n", "line 2: 'a-b' is not a GLDv2 image id"),
    ("path,landmark_id\na.jpg,1\n", "all 1 images are of one landmark"),
    ("path,landmark_id\n", "lists no images"),
])
def test_a_bad_csv_names_the_line(tmp_path, text, expected):
    _image(tmp_path / "a.jpg")
    csv_path = tmp_path / "train.csv"
    csv_path.write_text(text)
    with pytest.raises(InputError, match=expected):
        read_training_csv(csv_path, tmp_path)


def test_the_cli_reports_a_bad_csv_without_a_traceback(tmp_path, capsys):
    (tmp_path / "bad.csv").write_text("path,landmark_id\nnothere.jpg,1\n")
    code = main(["--quiet", "train", "retrieval", "--csv", str(tmp_path / "bad.csv"),
                 "--images", str(tmp_path), "--out", str(tmp_path / "out")])
    assert code == 2
    error = capsys.readouterr().err
    assert "bad.csv line 2: image" in error and "Traceback" not in error
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_trained_checkpoint_runs_end_to_end_with_whitening(trained, strecha_cache, tmp_path,
                                                           monkeypatch):
    """`rlocs run retrieval-resnet-gem-whiten` on fountain-P11 with the tiny checkpoint found
    through $RLOCS_WEIGHTS; the whitening learned at mapping time comes back from the map."""
    from rlocs_core.io.sessions import read_session, read_session_image
    from rlocs_core.maps.storage import GLOBAL_STATE, load_map
    from rlocs_core.registry.recipes import load_recipe
    from rlocs_plugins.resnet_gem import ResNetGem

    out_dir, _ = trained
    monkeypatch.setenv("RLOCS_WEIGHTS", str(out_dir))
    scene = strecha_scene("fountain-P11")
    overrides = ["global_descriptor.params.depth=18", "global_descriptor.params.dim=32",
                 "global_descriptor.params.max_size=128"]
    out = tmp_path / "run"
    code = main(["--quiet", "run", "retrieval-resnet-gem-whiten", "--mapping",
                 str(scene / "mapping"), "--query", str(scene / "query"), "--ground-truth",
                 str(scene / "ground_truth" / "trajectories.txt"), "--out", str(out),
                 "--cache", str(strecha_cache),
                 *[arg for o in overrides for arg in ("--set", o)]])
    assert code == 0
    assert {"whitening_mean", "whitening_projection"} <= set(np.load(out / "map" / GLOBAL_STATE))
    scene_map = load_map(out / "map")
    recipe = load_recipe(REPO / "recipes" / "retrieval-resnet-gem-whiten.yaml",
                         overrides)
    fresh = ResNetGem(ResNetGem.Params.model_validate(recipe.global_descriptor.params))
    fresh.load_state(scene_map.global_state)
    first = read_session(scene / "mapping", require_poses=True).images[0]
    np.testing.assert_allclose(fresh.describe(read_session_image(first)),
                               scene_map.global_descriptors[0], atol=1e-5)
    evaluation = json.loads((out / "evaluation.json").read_text())
    # Measured: every query within (0.25 m, 2 deg), as with DenseVLAD on this clean scene.
    assert evaluation["num_localized"] == evaluation["num_queries"] == 3
    assert evaluation["recall"][0] == 100.0
