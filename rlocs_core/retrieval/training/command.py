"""`rlocs train retrieval`: arguments and handler."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rlocs_core.errors import InputError

DEFAULTS_HELP = "(default: %(default)s)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rlocs train retrieval`."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--csv", type=Path, help="training CSV: GLDv2 train.csv "
                        "(id,url,landmark_id), train_clean.csv (landmark_id,images) or "
                        "path,landmark_id (docs/retrieval.md)")
    source.add_argument("--from-scenes", type=Path, nargs="+", metavar="DIR",
                        help="kapture sessions or image folders, one landmark each "
                        "(SCENE/mapping is labelled SCENE); writes OUT/scenes.csv")
    parser.add_argument("--images", type=Path, default=None,
                        help="image root the CSV's ids or relative paths are under")
    parser.add_argument("--out", type=Path, required=True,
                        help="output directory: checkpoints, resnet_gem.pt, training.json; "
                        "a run left there is resumed")
    network = parser.add_argument_group("network")
    network.add_argument("--depth", type=int, default=50, choices=[18, 34, 50, 101],
                         help=f"ResNet depth; 18/34 for quick runs {DEFAULTS_HELP}")
    network.add_argument("--dim", type=int, default=512, help=f"descriptor size {DEFAULTS_HELP}")
    network.add_argument("--gem-p", type=float, default=3.0, help=f"GeM power {DEFAULTS_HELP}")
    network.add_argument("--learn-p", action="store_true", help="learn GeM's p (fixed otherwise)")
    loss = parser.add_argument_group("loss and optimisation")
    loss.add_argument("--scale", type=float, default=30.0, help=f"ArcFace s {DEFAULTS_HELP}")
    loss.add_argument("--margin", type=float, default=0.15,
                      help=f"ArcFace additive angular margin m, radians {DEFAULTS_HELP}")
    length = loss.add_mutually_exclusive_group()
    length.add_argument("--iterations", type=int, default=None, help="batches (default 1000)")
    length.add_argument("--epochs", type=float, default=None, help="passes over the set")
    loss.add_argument("--batch-size", type=int, default=16, help=DEFAULTS_HELP)
    loss.add_argument("--lr", type=float, default=1e-3, help=f"AdamW, cosine decay {DEFAULTS_HELP}")
    loss.add_argument("--weight-decay", type=float, default=1e-4, help=DEFAULTS_HELP)
    loss.add_argument("--image-size", type=int, default=224,
                      help=f"side of the square training crops {DEFAULTS_HELP}")
    loss.add_argument("--checkpoint-every", type=int, default=50,
                      help=f"iterations {DEFAULTS_HELP}")
    parser.add_argument("--seed", type=int, default=0, help=DEFAULTS_HELP)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                        help="auto: CUDA when torch sees a GPU, else CPU")


def command_train_retrieval(args: Any) -> None:
    """Train ResNet-GeM with the ArcFace loss on the CSV (or scenes) given."""
    from rlocs_core.retrieval.training.data import (
        read_training_csv,
        scenes_training_set,
        write_plain_csv,
    )
    from rlocs_core.retrieval.training.training import (
        TrainingConfig,
        iterations_for_epochs,
        train,
    )

    _check_positive(args)
    if args.from_scenes:
        data = scenes_training_set(args.from_scenes)
    else:
        data = read_training_csv(args.csv, args.images)
    iterations = args.iterations if args.iterations is not None else (
        iterations_for_epochs(args.epochs, len(data.paths), args.batch_size)
        if args.epochs is not None else 1000)
    config = TrainingConfig(
        depth=args.depth, dim=args.dim, gem_p=args.gem_p, learn_p=args.learn_p,
        scale=args.scale, margin=args.margin, iterations=iterations,
        batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
        image_size=args.image_size, seed=args.seed, device=args.device,
        checkpoint_every=args.checkpoint_every,
    )
    print(f"training ResNet{config.depth}-GeM-ArcFace (dim {config.dim}) on {len(data.paths)} "
          f"images of {len(data.landmarks)} landmarks, {iterations} iterations")
    report = train(config, data, args.out, show_progress=not args.quiet)
    if args.from_scenes:
        write_plain_csv(data, Path(args.out) / "scenes.csv")
    after = report["separation_after"]
    print(f"loss {report['first_loss']:.3f} -> {report['last_loss']:.3f}; mean cosine same "
          f"landmark {after['same']:.3f}, other {after['other']:.3f}; wrote "
          f"{Path(args.out) / report['weights']}")


def _check_positive(args: Any) -> None:
    for name in ("dim", "batch_size", "image_size", "checkpoint_every", "iterations"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise InputError(f"--{name.replace('_', '-')} must be at least 1, got {value}")
    for name in ("scale", "lr", "gem_p", "epochs"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            raise InputError(f"--{name.replace('_', '-')} must be positive, got {value}")
    if not 0 <= args.margin < 3.14159:
        raise InputError(f"--margin must be in [0, pi) radians, got {args.margin}")
    if args.image_size < 32:
        raise InputError(f"--image-size must be at least 32 (ResNet downsamples 32x), "
                         f"got {args.image_size}")
