"""What an import did with one bag, printed so a user sees what was kept and why the rest was not."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hybridnav.data.bags.cuts import Cut


@dataclass
class BagSummary:
    bag: Path
    duration_s: float
    frames: int  # resampled frames over the recording
    kept: int  # frames in the written pieces
    files: list[Path] = field(default_factory=list)
    cuts: list[Cut] = field(default_factory=list)
    short_dropped: int = 0  # good frames in pieces under min_frames
    camera_pose: str = ""  # where cam_to_robot came from

    def lines(self) -> list[str]:
        out = [
            f"{self.bag}: {self.duration_s:.1f} s, kept {self.kept} of {self.frames} frames as "
            f"{len(self.files)} file(s), {len(self.cuts)} cut(s); camera pose from {self.camera_pose}"
        ]
        out += [f"  cut {cut.describe()}" for cut in self.cuts]
        if self.short_dropped:
            out.append(f"  dropped {self.short_dropped} good frames in pieces under min_frames")
        out += [f"  wrote {path}" for path in self.files]
        return out
