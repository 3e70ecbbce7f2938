"""Where a resampled recording is cut, and why, in the words of the per-bag summary.

The policy is the readers' (hybridnav.data.segments): bad frames are never bridged, the good runs
between them become pieces `<recording>#<k>`, and pieces under min_frames are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridnav.data.bags.resample import Frames
from hybridnav.data.segments import good_runs


@dataclass(frozen=True)
class Cut:
    """One stretch of bad frames: where it starts (s into the recording), how long it is, and why."""

    start_s: float
    frames: int
    reasons: tuple[str, ...]

    def describe(self) -> str:
        return f"at {self.start_s:.1f} s, {self.frames} frames: {'; '.join(self.reasons)}"


def cut_frames(frames: Frames, min_frames: int) -> tuple[list[slice], list[Cut]]:
    """The kept runs of good frames, and every stretch of bad ones with its reasons."""
    bad = np.zeros(len(frames), dtype=bool)
    for mask in frames.bad.values():
        bad |= mask
    cuts = []
    for run in good_runs(bad, 1):
        reasons = tuple(reason for reason, mask in frames.bad.items() if mask[run].any())
        cuts.append(Cut(float(frames.t[run.start] - frames.t[0]), run.stop - run.start, reasons))
    return good_runs(~bad, min_frames), cuts
