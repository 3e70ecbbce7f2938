"""Logs stay readable: sparse plain progress lines off a terminal, no 'nan' rates."""

from __future__ import annotations

from hybridnav.eval.closed_loop.sweep import sweep_line
from hybridnav.progress import LogLines, bar, progress


def test_progress_off_a_terminal_is_a_few_plain_lines(capsys):
    b = bar("train", total=500, unit="batch")
    assert isinstance(b, LogLines)
    for _ in range(500):
        b.update(1)
        b.set_postfix(loss=0.5)
    b.close()
    list(progress(range(1000), desc="predict"))
    err = capsys.readouterr().err
    assert "\r" not in err
    assert err.splitlines() == [line for line in err.splitlines() if line]  # no blank lines either
    assert len(err.splitlines()) == 4  # start and end of each
    assert "500/500" in err and "loss=0.5" in err


def test_a_resumed_sweep_that_ran_nothing_prints_no_rate():
    done = {"ran": 0, "ok": 0, "failed": 0, "skipped": 24, "total": 24, "episodes_per_min": None}
    assert "nan" not in sweep_line(done) and "episodes/min" not in sweep_line(done)
    assert "12.00 episodes/min" in sweep_line({**done, "ran": 6, "ok": 6, "episodes_per_min": 12.0})
