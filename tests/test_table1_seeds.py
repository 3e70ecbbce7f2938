"""Table I over training seeds: a row per seed, the mean with a t-interval, the orderings that hold in every seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_offline import LabelOracle, _records

from hybridnav.checkpoint import save_checkpoint
from hybridnav.data.recon import write_recon
from hybridnav.errors import HybridnavError
from hybridnav.eval.offline.seeds import comparison_lines, group_summary
from hybridnav.eval.offline.temporal_distance import parse_models, run_offline
from hybridnav.eval.stats import t_interval


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recon")
    for name, rec in _records(n=5):
        write_recon(out / f"{name}.hdf5", rec)
    return out


def _seed_checkpoint(path: Path, sign: float, seed: int) -> Path:
    save_checkpoint(path, LabelOracle(sign), "label-oracle-test", trainer={"seed": seed, "epoch": 1, "epochs": 1})
    return path


def test_t_interval_matches_the_textbook():
    mean, lo, hi = t_interval(np.array([80.0, 84.0, 82.0]))
    assert mean == 82.0 and hi - mean == pytest.approx(4.303 * 2.0 / np.sqrt(3), rel=1e-6)
    assert t_interval(np.array([5.0])) == (5.0, 5.0, 5.0)


def test_a_label_given_per_seed_gives_seed_rows_their_mean_and_the_orderings(data_dir, tmp_path):
    ckpt = tmp_path / "ckpt"
    specs = [f"mixed={_seed_checkpoint(ckpt / f'm{s}', 1.0 if s < 2 else -1.0, s)}" for s in range(3)]
    specs += [f"perfect={_seed_checkpoint(ckpt / f'p{s}', 1.0, s)}" for s in range(3)]
    specs += [f"worst={_seed_checkpoint(ckpt / f'w{s}', -1.0, s)}" for s in range(3)]
    rows = run_offline(data_dir, parse_models(specs), tmp_path / "t1", device="cpu")
    assert [r for r in rows if r.startswith("mixed")] == ["mixed (seed 0)", "mixed (seed 1)", "mixed (seed 2)"]
    assert [rows[f"mixed (seed {s})"]["far_close"][0] for s in range(3)] == [100.0, 100.0, 0.0]
    summary = json.loads((tmp_path / "t1" / "table1.json").read_text())["seeds"]
    mean, lo, hi, low_seed, high_seed = summary["mixed"]["far_close"]
    assert mean == pytest.approx(200 / 3) and lo < 0 < 100 < hi and (low_seed, high_seed) == (0.0, 100.0)
    md = (tmp_path / "t1" / "table1.md").read_text()
    assert "## Across training seeds" in md and "| mixed | 0, 1, 2 | 66.7 [" in md
    assert "far/close (%): perfect > worst in every seed (3)" in md
    assert "far/close (%): mixed > perfect in 0 of 3 seeds, no ordering holds" in md
    csv_rows = (tmp_path / "t1" / "table1.csv").read_text().splitlines()
    assert csv_rows[0].endswith(",train_seed") and csv_rows[1].endswith(",0")


def test_seed_rows_must_be_one_model_with_distinct_seeds(data_dir, tmp_path):
    twice = [f"a={_seed_checkpoint(tmp_path / f'x{i}', 1.0, 7)}" for i in range(2)]
    with pytest.raises(HybridnavError, match="second checkpoint trained with seed 7"):
        run_offline(data_dir, parse_models(twice), tmp_path / "t1", device="cpu")
    with pytest.raises(HybridnavError, match="given twice"):
        parse_models([twice[0], twice[0]])


def test_the_papers_ordering_is_checked_seed_by_seed():
    def group(name: str, values: list[float]) -> dict:
        return {"registry_name": name, "by_seed": {s: {"far_close": v} for s, v in enumerate(values)}}

    summary = {
        "LBPM": group("lbpm", [90, 91, 80]),
        "GNM": group("gnm", [85, 86, 85]),
        "ViKiNG": group("viking", [80, 82, 81]),
    }
    lines = comparison_lines(summary, ["far_close"], {"far_close": "far/close"})
    assert lines[-1] == "the paper's ordering LBPM > GNM > ViKiNG (far/close) holds in 2 of 3 seeds; not in seed 2"
    assert group_summary({}, ["far_close"]) == {}
