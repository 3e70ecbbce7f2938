"""The settings that glue a navigation stack's components together, with their only defaults.

An experiment file's [[agents]] tables take these keys directly (docs/experiments.md); the
attribute docstrings below are the meanings printed there.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Annotated

from hybridnav.errors import HybridnavError
from hybridnav.schema import Fraction, NonNegative, Positive, Range, checked

PRECISIONS = ("fp32", "bf16")
LOCAL_RUNTIMES = ("auto", "torch", "onnxruntime")


@checked
@dataclass(frozen=True)
class StackConfig:
    decision_hz: Annotated[float, Range(gt=0.0, le=100.0, why="each decision runs the local model")] = 4.0
    """Local-planner decisions per second."""
    control_hz: Annotated[float, Range(gt=0.0, le=1000.0, why="each command runs the tracker")] = 10.0
    """Tracker commands per second; the stack hands the tracker this period (the MPC's step). At most one per
    world step."""
    num_candidates: Annotated[int, Range(ge=1, le=1024, why="each candidate is scored every decision")] = 8
    """Candidates K the local planner proposes per decision."""
    context_spacing_s: Positive = 0.25
    """Seconds between context frames: the training data's spacing (RECON's 4 Hz), whatever the decision
    rate."""
    replan_distance_m: NonNegative = 3.0
    """Replan the global route when the robot strays farther than this from it."""
    planning_time_s: Annotated[float, Range(gt=0.0, le=600.0, why="every replan waits this long")] = 0.5
    """Time budget of one global plan, seconds."""
    cost_weight: NonNegative = 1.0
    """w in the planner's cost per metre 1 + w·(−log p) of the global model's probability p."""
    p_lethal: Fraction = 0.05
    """Probabilities below this are lethal in the planner's cost map."""
    robot_radius_m: NonNegative = 0.3
    """Cells this close to a lethal cell are lethal too (cost-map inflation); 0 disables it."""
    waypoint_switch_m: float | None = None
    """Move on to the next route waypoint once the robot's own estimate puts it this close (m); None: the
    mission's waypoint radius. With imperfect localisation a robot aims inside the radius, so that it is
    within the radius in truth when it switches."""
    gnss_window_s: Annotated[float, Range(gt=0.0, why="inf: every fix")] = float("inf")
    """How far back the GNSS−odometry offset is averaged (an exponential window, seconds) to place GNSS goals in
    the odometry frame. inf, a plain mean of every fix, is right for exact odometry; drifting odometry needs a
    window short enough to follow the drift (tens of seconds on the rough terrain, docs/sensors.md)."""
    local_precision: str = "fp32"
    """"bf16" runs a torch local model's decision step under bf16 autocast in channels_last (CPU AMX, CUDA),
    candidates within about 1 cm of fp32. Refused on a CPU without bf16 instructions (AVX512-BF16 or AMX),
    where it runs emulated and many times slower than fp32 (docs/speed.md)."""
    local_runtime: str = "auto"
    """What runs the local planner's decision step: "torch" (eager), "onnxruntime" (its convolutions as exported ONNX
    graphs, CPU, fp32: several times faster than eager, candidates within 1e-5 m; docs/speed.md), or "auto":
    onnxruntime where the planner can export itself (lbpm, gnm, viking) and runs on the CPU in fp32, torch
    otherwise."""

    def __post_init__(self) -> None:
        if self.local_precision not in PRECISIONS:
            raise HybridnavError(
                f"key 'local_precision' must be one of {', '.join(PRECISIONS)}, got {self.local_precision!r}"
            )
        if self.local_runtime not in LOCAL_RUNTIMES:
            raise HybridnavError(
                f"key 'local_runtime' must be one of {', '.join(LOCAL_RUNTIMES)}, got {self.local_runtime!r}"
            )
        if self.local_runtime == "onnxruntime" and self.local_precision == "bf16":
            raise HybridnavError(
                "keys 'local_runtime' = \"onnxruntime\" and 'local_precision' = \"bf16\" exclude "
                "each other (bf16 is a torch autocast path); drop one of them"
            )
        if self.waypoint_switch_m is not None and not self.waypoint_switch_m > 0:
            raise HybridnavError(f"key 'waypoint_switch_m' must be > 0 (or unset), got {self.waypoint_switch_m!r}")


STACK_KEYS = tuple(f.name for f in fields(StackConfig))
