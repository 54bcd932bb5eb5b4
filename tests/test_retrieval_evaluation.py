"""The revisited Oxford/Paris protocol on hand-made rankings whose mAP is worked out by hand,
and `rlocs evaluate retrieval` on a constructed gnd pickle."""

import json
import os
import pickle

import numpy as np
import pytest

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError
from rlocs_core.retrieval.revisited import (
    RevisitedGroundTruth,
    compute_map,
    evaluate_revisited,
    query_scores,
    read_ground_truth,
    read_ranks,
)


def ranking(*first: int, size: int = 10) -> np.ndarray:
    """The database indices ``first`` in this order, then the others in index order."""
    return np.array([*first, *(i for i in range(size) if i not in first)])


# Each case: ranking, positives, junk, AP and P@1, P@5, P@10 worked out by hand.
CASES = {
    # positives at ranks 0 and 3: AP = 1/2 (1+1)/2 + 1/2 (1/3+2/4)/2 = 17/24;
    # P@k is taken at min(k, 4), the rank of the last positive: 1, 2/4, 2/4
    "no junk": (ranking(0, 1, 2, 3), [0, 3], [], 17 / 24, [1.0, 0.5, 0.5]),
    # the junk image at rank 1 is removed: the positive moves from rank 3 to rank 2,
    # AP = (0/2 + 1/3)/2 = 1/6; P@1 = 0, P@5 = P@10 = 1/3 (taken at rank 3)
    "junk before the positive": (ranking(0, 1, 2, 3), [3], [1], 1 / 6, [0.0, 1 / 3, 1 / 3]),
    # junk after the last positive changes nothing
    "junk after the positive": (ranking(3, 5, 7), [3], [7], 1.0, [1.0, 1.0, 1.0]),
    # two junk images before both positives: ranks 2, 4 become 0, 2:
    # AP = 1/2 (1+1)/2 + 1/2 (1/2 + 2/3)/2 = 19/24; P@k at min(k, 3): 1, 2/3, 2/3
    "junk before every positive": (ranking(8, 9, 0, 1, 2), [0, 2], [8, 9], 19 / 24,
                                   [1.0, 2 / 3, 2 / 3]),
    # a positive absent from a truncated ranking still counts in the recall step:
    # AP = 1/2 (1+1)/2 = 1/2
    "positive not ranked": (np.array([0, 1]), [0, 9], [], 0.5, [1.0, 1.0, 1.0]),
    "no positive ranked": (np.array([1, 2]), [5], [], 0.0, [0.0, 0.0, 0.0]),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_hand_computed_average_precision(case):
    ranked, positives, junk, ap, precisions = CASES[case]
    found_ap, found_precisions = query_scores(ranked, np.array(positives), np.array(junk))
    assert found_ap == pytest.approx(ap, abs=1e-9)
    np.testing.assert_allclose(found_precisions, precisions, atol=1e-9)


def test_queries_without_positives_are_left_out_of_the_means():
    ranks = np.stack([ranking(0, 1, 2, 3), ranking(0, 1, 2, 3), ranking(1, 2)], axis=1)
    gnd = [{"ok": np.array([0, 3]), "junk": np.array([])},
           {"ok": np.array([]), "junk": np.array([0])},  # no positive: NaN, not 0
           {"ok": np.array([3]), "junk": np.array([1])}]
    result = compute_map(ranks, gnd)
    assert np.isnan(result.average_precisions[1])
    assert result.mean_ap == pytest.approx((17 / 24 + 1 / 6) / 2, abs=1e-9)
    assert result.mean_precision[5] == pytest.approx((0.5 + 1 / 3) / 2, abs=1e-9)
    empty = compute_map(ranks[:, 1:2], gnd[1:2])
    assert np.isnan(empty.mean_ap) and empty.to_json()["mAP"] is None


def brute_force_ap(ranked: np.ndarray, positives: set, junk: set) -> float:
    """An independent formulation: drop the junk from the list, then integrate."""
    kept = [image for image in ranked if image not in junk]
    ap, hits = 0.0, 0
    for rank, image in enumerate(kept):
        if image in positives:
            before = 1.0 if rank == 0 else hits / rank
            hits += 1
            ap += (before + hits / (rank + 1)) / 2 / len(positives)
    return ap


def test_matches_an_independent_formulation_on_random_rankings():
    rng = np.random.default_rng(0)
    for _ in range(200):
        ranked = rng.permutation(60)[: rng.integers(5, 61)]
        labels = rng.choice(3, 60, p=[0.7, 0.15, 0.15])
        positives, junk = np.flatnonzero(labels == 1), np.flatnonzero(labels == 2)
        if len(positives) == 0:
            continue
        ap, _ = query_scores(ranked, positives, junk)
        assert ap == pytest.approx(brute_force_ap(ranked, set(positives), set(junk)), abs=1e-12)


def ground_truth(num_db: int = 10) -> dict:
    """Two queries in revisitop's layout (lists for one, numpy arrays for the other)."""
    return {
        "imlist": [f"db_{i:03d}" for i in range(num_db)],
        "qimlist": ["query_a", "query_b"],
        "gnd": [
            {"bbx": [10.0, 20.0, 100.0, 200.0], "easy": [0], "hard": [3], "junk": [1]},
            {"bbx": np.array([0.0, 0.0, 5.0, 5.0]), "easy": np.array([], np.int64),
             "hard": np.array([5, 6]), "junk": np.array([4])},
        ],
    }


def test_protocols_split_easy_hard_and_junk():
    gnd = ground_truth()
    truth = RevisitedGroundTruth(gnd["imlist"], gnd["qimlist"], gnd["gnd"])
    # query a ranks 1 (junk), 3 (hard), 2, 0 (easy); query b ranks 4 (junk), 5, 6 (hard)
    ranks = np.stack([ranking(1, 3, 2, 0), ranking(4, 5, 6)], axis=1)
    results = evaluate_revisited(ranks, truth)
    # Easy, query a: 1 and 3 ignored, 0 at rank 1: (0 + 1/2)/2. Query b has no easy image.
    assert results["easy"].mean_ap == pytest.approx(0.25, abs=1e-9)
    assert np.isnan(results["easy"].average_precisions[1])
    # Medium, query a: 1 ignored, 3 and 0 at ranks 0, 2: 19/24; query b: 5, 6 at 0, 1: 1
    assert results["medium"].mean_ap == pytest.approx((19 / 24 + 1) / 2, abs=1e-9)
    # Hard, query a: 1 and 0 ignored, 3 at rank 0: 1; query b as Medium: 1
    assert results["hard"].mean_ap == pytest.approx(1.0, abs=1e-9)


@pytest.fixture
def gnd_file(tmp_path):
    path = tmp_path / "gnd_rtoy10.pkl"
    path.write_bytes(pickle.dumps(ground_truth()))
    return path


def test_gnd_pickle_round_trip(gnd_file):
    truth = read_ground_truth(gnd_file)
    assert truth.name == "rtoy10" and truth.qimlist == ["query_a", "query_b"]
    assert truth.gnd[0]["hard"].tolist() == [3] and truth.gnd[1]["hard"].tolist() == [5, 6]
    np.testing.assert_array_equal(truth.gnd[0]["bbx"], [10, 20, 100, 200])


def test_cli_prints_table_one_and_writes_json_and_csv(gnd_file, tmp_path, capsys):
    ranks = np.stack([ranking(1, 3, 2, 0), ranking(4, 5, 6)], axis=1)
    np.save(tmp_path / "ranks.npy", ranks)
    out = tmp_path / "eval"
    assert main(["evaluate", "retrieval", "--gnd", str(gnd_file), "--ranks",
                 str(tmp_path / "ranks.npy"), "--label", "toy", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "rtoy10" in printed and "Medium" in printed and "Hard" in printed
    assert "toy" in printed and f"{100 * (19 / 24 + 1) / 2:.2f}" in printed
    figures = json.loads((out / "retrieval_evaluation.json").read_text())["datasets"]["rtoy10"]
    assert figures["medium"]["mAP"] == pytest.approx(100 * (19 / 24 + 1) / 2, abs=1e-4)
    assert figures["easy"]["num_queries_evaluated"] == 1
    assert figures["easy"]["per_query_ap"] == [25.0, None]
    rows = (out / "retrieval_evaluation.csv").read_text().splitlines()
    assert rows[0].startswith("label,dataset,protocol,mAP,mP@1") and len(rows) == 4


def test_pairs_file_gives_the_same_rankings(gnd_file, tmp_path):
    truth = read_ground_truth(gnd_file)
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("# query, map image, score\n"
                     "query_a, jpg/db_001.jpg, 0.9\nquery_a, db_003, 0.8\n"
                     "query_b, db_006, 0.1\nquery_b, db_004, 0.7\nquery_b, db_005, 0.5\n"
                     "query_a, db_002, 0.3\nquery_a, db_000, 0.2\n")
    ranks = read_ranks(pairs, truth)
    assert [r.tolist() for r in ranks] == [[1, 3, 2, 0], [4, 5, 6]]
    results = evaluate_revisited(ranks, truth)
    assert results["medium"].mean_ap == pytest.approx((19 / 24 + 1) / 2, abs=1e-9)


def test_bad_inputs_are_named(gnd_file, tmp_path):
    truth = read_ground_truth(gnd_file)
    with pytest.raises(InputError, match="does not exist"):
        read_ground_truth(tmp_path / "missing.pkl")
    evil = tmp_path / "gnd_evil.pkl"

    class Evil:
        def __reduce__(self):
            return (os.system, ("true",))

    evil.write_bytes(pickle.dumps({"imlist": Evil()}))
    with pytest.raises(InputError, match="system is not allowed in a ground-truth file"):
        read_ground_truth(evil)
    broken = tmp_path / "gnd_broken.pkl"
    broken.write_bytes(pickle.dumps({**ground_truth(), "gnd": [{"easy": [0], "hard": [],
                                                                  "junk": [42]}] * 2}))
    with pytest.raises(InputError, match=r"gnd\[0\]\['junk'\] holds indices outside imlist"):
        read_ground_truth(broken)
    np.save(tmp_path / "wide.npy", np.zeros((10, 3), np.int64))
    with pytest.raises(InputError, match=r"shape \(database, 2 queries\)"):
        read_ranks(tmp_path / "wide.npy", truth)
    np.save(tmp_path / "twice.npy", np.zeros((2, 2), np.int64))
    with pytest.raises(InputError, match="query query_a lists a database image twice"):
        read_ranks(tmp_path / "twice.npy", truth)
    (tmp_path / "partial.txt").write_text("query_a, db_001\n")
    with pytest.raises(InputError, match=r"no ranked images for 1 queries \(e.g. query_b\)"):
        read_ranks(tmp_path / "partial.txt", truth)
    (tmp_path / "unknown.txt").write_text("query_a, db_001\nquery_b, nowhere\n")
    with pytest.raises(InputError, match=r"unknown.txt:2: image 'nowhere' is not in"):
        read_ranks(tmp_path / "unknown.txt", truth)
    assert main(["evaluate", "retrieval", "--gnd", str(gnd_file), "--gnd", str(gnd_file),
                 "--ranks", str(tmp_path / "unknown.txt")]) == 2
