"""Training the paper's network: data discovery, OHEM and the schedule by hand, a short
seeded CPU run that learns, resuming after a kill, and bad input named with the fix."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError, RecipeError
from rlocs_core.segmentation.bisenetv2.checkpoint import load_network
from rlocs_core.segmentation.bisenetv2.network import BiSeNetV2
from rlocs_core.segmentation.datasets import (
    AugmentConfig,
    TrainingStream,
    augment,
    find_samples,
    synthetic_samples,
)
from rlocs_core.segmentation.metrics import mean_iou
from rlocs_core.segmentation.training import (
    CHECKPOINT,
    MODEL,
    SUMMARY,
    confusion_on,
    learning_rate,
    load_training_config,
    ohem_cross_entropy,
    train_segmenter,
)
from tests.conftest import SHARED

# Small networks on CPU: see tests/conftest.py, library_threads.
pytestmark = pytest.mark.usefixtures("single_threaded")

CITYSCAPES = SHARED / "datasets" / "cityscapes_sample"
FRAME = "frankfurt_000000_000294"


@pytest.fixture
def cityscapes() -> Path:
    if not CITYSCAPES.is_dir():
        pytest.skip(f"{CITYSCAPES} is absent: the Cityscapes frame comes with ../shared")
    return CITYSCAPES


def _small(**overrides):
    """A short CPU run of the baseline network with a narrow head."""
    settings = {"batch_size": 4, "optimizer": "adamw", "lr": 0.002, "warmup_iterations": 0,
                "aux_weight": 0.4,
                "augment.crop": (96, 128), "augment.scale_range": (0.75, 1.25),
                "network.head_channels": 128}
    return load_training_config(None, {**settings, **overrides})


def test_the_three_layouts_are_found(cityscapes, small_scene, tmp_path):
    flat = find_samples(cityscapes)
    assert [s.image.name for s in flat] == [f"{FRAME}_leftImg8bit.png"]
    nested = tmp_path / "cityscapes"
    for folder, suffix in (("leftImg8bit", "_leftImg8bit.png"),
                           ("gtFine", "_gtFine_labelTrainIds.png")):
        (nested / folder / "val" / "frankfurt").mkdir(parents=True)
        shutil.copy(cityscapes / f"{FRAME}{suffix}", nested / folder / "val" / "frankfurt")
    found = find_samples(nested, split="val")
    assert [(s.image.parent.name, s.label.parent.parent.name) for s in found] == [
        ("frankfurt", "val")]
    synthetic = find_samples(small_scene)
    assert len(synthetic) == 8 + 3 + 3  # mapping, day and night queries of the fixture
    assert synthetic_samples(small_scene, ("mapping",))[0].label.name == "map_0000.labels.png"


def test_augmentation_is_seeded_and_keeps_labels_aligned(cityscapes):
    stream = TrainingStream(find_samples(cityscapes), AugmentConfig(crop=(64, 96)), 7, 10)
    image, labels = stream[3]
    again, labels_again = stream[3]
    assert torch.equal(image, again) and torch.equal(labels, labels_again)
    assert image.shape == (3, 64, 96) and labels.shape == (64, 96)
    assert not torch.equal(stream[4][1], labels)
    # A crop bigger than the image is padded: black image, ignored labels.
    rgb = np.full((10, 20, 3), 200, np.uint8)
    crop, crop_labels = augment(rgb, np.zeros((10, 20), np.uint8),
                                AugmentConfig(crop=(30, 40), scale_range=(1, 1), flip=False),
                                np.random.default_rng(0))
    assert crop.shape == (30, 40, 3) and (crop_labels == 255).sum() == 30 * 40 - 10 * 20
    assert (crop[crop_labels == 255] == 0).all() and (crop[crop_labels == 0] == 200).all()


def test_ohem_keeps_the_hard_pixels_and_at_least_min_kept():
    # Four pixels of class 0 with p(class 0) = 0.9, 0.6, 0.3 and one ignored (255).
    probabilities = torch.tensor([0.9, 0.6, 0.3, 0.5])
    logits = torch.stack([probabilities.log(), (1 - probabilities).log()]).view(1, 2, 1, 4)
    labels = torch.tensor([[[0, 0, 0, 255]]])
    losses = -torch.log(probabilities[:3])
    hard = ohem_cross_entropy(logits, labels, threshold=0.7, min_kept_fraction=0.1)
    assert math.isclose(hard.item(), losses[1:].mean().item(), rel_tol=1e-6)
    kept = ohem_cross_entropy(logits, labels, threshold=0.2, min_kept_fraction=0.5)
    assert math.isclose(kept.item(), losses[2].item(), rel_tol=1e-6)  # none above: the top 1
    everything = ohem_cross_entropy(logits, labels, threshold=1.0, min_kept_fraction=1.0)
    assert math.isclose(everything.item(), losses.mean().item(), rel_tol=1e-6)
    assert ohem_cross_entropy(logits, torch.full_like(labels, 255), 0.7, 0.1).item() == 0.0


def test_learning_rate_warms_up_then_decays_polynomially():
    config = load_training_config(None, {"iterations": 110, "warmup_iterations": 10,
                                         "lr": 0.05, "poly_power": 0.9})
    assert math.isclose(learning_rate(config, 0), 0.005)
    assert math.isclose(learning_rate(config, 10), 0.05)
    assert math.isclose(learning_rate(config, 60), 0.05 * 0.5 ** 0.9)
    assert learning_rate(config, 110) == 0.0


@pytest.mark.slow
def test_a_short_seeded_cpu_run_learns(cityscapes, small_scene, tmp_path):
    data = [cityscapes, small_scene]
    samples = [sample for root in data for sample in find_samples(root)]
    config = _small(iterations=30)
    torch.manual_seed(config.seed)
    untrained = mean_iou(confusion_on(BiSeNetV2(config.network), samples))
    model = train_segmenter(data, tmp_path / "run", config, "cpu", show_progress=False)
    losses = json.loads((tmp_path / "run" / SUMMARY).read_text())["losses"]
    trained = mean_iou(confusion_on(load_network(model)[0], samples))
    # Measured on 2026-12-25 (this config, one thread): loss 7.00 (mean of the first 5
    # iterations) -> 2.85 (last 5), ratio 0.41; mIoU on the training images 0.00001
    # untrained -> 0.106. Broken loops: with every label image's pixels shuffled the loss
    # falls too (6.94 -> 3.39: it learns the class frequencies) but the mIoU on the true
    # labels is 0.054 (building everywhere); without optimizer steps (measured at 60
    # iterations) the loss stays 7.63 -> 7.60 and the mIoU is 0.006. So the loss bound
    # catches a loop that does not step, the mIoU bound one that learns from the wrong
    # labels (or feeds training other inputs than inference). (60 iterations gave 0.42 and
    # 0.159 against 0.058 shuffled, in twice the time.)
    assert len(losses) == 30
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    assert untrained < 0.05 and trained > 0.08


def test_resume_after_a_kill_equals_an_uninterrupted_run(cityscapes, tmp_path):
    # N = 1 iteration, killed, resumed to 2N; the paper's full network, so that the state
    # of DCN, ISSA and ASPP is checkpointed too.
    config = _small(iterations=2, checkpoint_every=1, batch_size=2,
                    **{"augment.crop": (64, 64), "network.aspp": True, "network.dcn": True,
                       "network.espcn": True, "network.issa": True})

    def kill_after_first(iteration: int, loss: float) -> None:
        if iteration == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_segmenter([cityscapes], tmp_path / "killed", config, "cpu", show_progress=False,
                        on_iteration=kill_after_first)
    state = torch.load(tmp_path / "killed" / CHECKPOINT, weights_only=True)["training"]
    assert state["iteration"] == 1 and not (tmp_path / "killed" / MODEL).exists()
    assert state["optimizer"]["state"]  # AdamW's moments were saved
    seen: list[int] = []
    resumed = train_segmenter([cityscapes], tmp_path / "killed", config, "cpu",
                              show_progress=False, on_iteration=lambda i, _: seen.append(i))
    assert seen == [2]
    straight = train_segmenter([cityscapes], tmp_path / "straight", config, "cpu",
                               show_progress=False)
    # Bit for bit: same data from (seed, position), restored random and optimizer state.
    a, b = load_network(resumed)[0].state_dict(), load_network(straight)[0].state_dict()
    for key in b:
        assert torch.equal(a[key], b[key]), key
    summaries = [json.loads((tmp_path / run / SUMMARY).read_text())
                 for run in ("killed", "straight")]
    assert summaries[0]["losses"] == summaries[1]["losses"]


def test_resuming_with_other_settings_is_refused(cityscapes, tmp_path):
    config = _small(iterations=1, batch_size=2, **{"augment.crop": (32, 32)})
    train_segmenter([cityscapes], tmp_path / "run", config, "cpu", show_progress=False)
    other = _small(iterations=2, batch_size=2, lr=0.1, **{"augment.crop": (32, 32)})
    with pytest.raises(InputError, match=r"other settings \(lr\)"):
        train_segmenter([cityscapes], tmp_path / "run", other, "cpu", show_progress=False)


def test_bad_data_and_configs_are_named_with_the_fix(cityscapes, tmp_path, capsys):
    with pytest.raises(InputError, match=r"nowhere does not exist"):
        find_samples(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty holds no training images.*leftImg8bit"):
        find_samples(tmp_path / "empty")
    (tmp_path / "unlabelled").mkdir()
    shutil.copy(cityscapes / f"{FRAME}_leftImg8bit.png", tmp_path / "unlabelled")
    with pytest.raises(InputError, match=r"have no label file.*labelTrainIds"):
        find_samples(tmp_path / "unlabelled")
    with pytest.raises(RecipeError, match=r"network\.issaa"):
        load_training_config(None, {"network.issaa": True})
    with pytest.raises(RecipeError, match=r"no-such-config does not exist.*bisenetv2-full"):
        load_training_config(Path("no-such-config"))
    assert load_training_config(Path("bisenetv2-full")).network.issa
    status = main(["train", "segmenter", "--data", str(tmp_path / "empty"),
                   "--out", str(tmp_path / "out"), "--iterations", "1"])
    assert status == 2 and "holds no training images" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_cli_trains_and_the_plugin_loads_the_result(cityscapes, tmp_path, capsys):
    out = tmp_path / "run"
    status = main(["--quiet", "train", "segmenter", "--data", str(cityscapes), "--out", str(out),
                   "--config", "bisenetv2-aspp", "--iterations", "2", "--batch-size", "2",
                   "--crop", "64x64", "--lr", "0.01", "--device", "cpu"])
    assert status == 0, capsys.readouterr().err
    assert {p.name for p in out.iterdir()} >= {CHECKPOINT, MODEL, SUMMARY}
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["config"]["augment"]["crop"] == [64, 64]
    assert summary["config"]["network"]["aspp"] and summary["iterations_done"] == 2
    from rlocs_plugins.bisenetv2 import BiSeNetV2Params, BiSeNetV2Segmenter

    plugin = BiSeNetV2Segmenter(BiSeNetV2Params(weights=str(out), device="cpu"))
    assert plugin.network.config.aspp
