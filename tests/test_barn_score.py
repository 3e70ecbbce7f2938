"""The BARN Challenge's score: success · OT / clip(AT, 2·OT, 8·OT), OT = reference length / top speed."""

from __future__ import annotations

import numpy as np
import pytest

from hybridnav.eval.closed_loop.metrics import barn_score, episode_metrics


def test_the_clip_has_three_regimes():
    # 10 m at 2 m/s: OT = 5 s
    assert barn_score(True, 10.0, 6.0, 2.0) == pytest.approx(0.5)  # faster than 2·OT: capped at 0.5
    assert barn_score(True, 10.0, 20.0, 2.0) == pytest.approx(0.25)  # 4·OT
    assert barn_score(True, 10.0, 100.0, 2.0) == pytest.approx(0.125)  # slower than 8·OT: floor
    assert barn_score(False, 10.0, 12.0, 2.0) == 0.0


def test_slower_on_the_same_path_scores_lower_where_spl_does_not():
    xy = np.stack([np.linspace(0, 10, 50), np.zeros(50)], axis=1)
    fast = episode_metrics(xy, 12.0, True, 0, 10.0, np.array([10.0, 0.0]), [], [], 2.0, max_speed_mps=1.5)
    slow = episode_metrics(xy, 40.0, True, 0, 10.0, np.array([10.0, 0.0]), [], [], 2.0, max_speed_mps=1.5)
    assert fast["spl"] == slow["spl"]
    assert fast["barn_score"] > slow["barn_score"] > 0
    assert episode_metrics(xy, 12.0, True, 0, 10.0, np.array([10.0, 0.0]), [], [], 2.0)["barn_score"] is None
