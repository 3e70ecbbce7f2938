"""OMPL planners over a cost map: RRT*, Informed RRT*, BIT*, PRM*, FMT*, RRTConnect.

Problem: `RealVectorStateSpace(2)` bounded by the map. Validity: a state is valid when its cell is
not lethal; motions are checked by a Python `MotionValidator` that tests every cell the segment
crosses (the compiled exact traversal of hybridnav.costmap.CostField), so no lethal cell is skipped between samples.

Objective: the cost integral ∫ c(s) ds along the route plus `length_weight`·length. It is one
`ob.OptimizationObjective` subclass, not `ob.StateCostIntegralObjective`: with ompl 2.0.1's bindings
Python overrides on that class are never called and the route silently becomes the shortest path.
Folding the length term into `motionCost` equals OMPL's MultiOptimizationObjective with weights
(1, length_weight) at half the Python callbacks. The integral is exact for the piecewise-constant
map (see hybridnav.costmap.CostField). The admissible heuristic (cheapest cost per metre ×
Euclidean distance) feeds the informed planners' pruning.

Progress: the anytime planners (RRT*, Informed RRT*, BIT*) resume their search on every `solve`
call, so they run in slices (5 ms doubling up to `PROGRESS_INTERVAL`, OMPL's
`Benchmark::Request::timeBetweenUpdates` default) and `last_stats["progress"]` gets (time, best cost, iterations, "
"route) after each slice,
the samples OMPL's Benchmark takes from `getPlannerProgressProperties`, which ompl 2.0.1's
bindings cannot return to Python. The others are not anytime and get one sample, at their solution.

After solving, the path is shortened with OMPL's `partialShortcutPath`, which only accepts
shortcuts that lower the objective (`reduceVertices`/`simplifyMax` do not: they pulled a cost-aware
route back onto the costly straight line), then re-scored with the same integral. An approximate
solution is never reported as found.

Seeding: OMPL's RNG seed is process-wide and only takes effect before the first planner samples, so
`seed` is applied once per process; time-bounded planning is not bit-reproducible anyway, because
how many samples fit into the budget depends on the CPU.
"""

from __future__ import annotations

import math
import time
from typing import Annotated, Any, ClassVar

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from hybridnav.costmap import CostField
from hybridnav.errors import HybridnavError
from hybridnav.geometry import path_length
from hybridnav.interfaces import GlobalPlanner
from hybridnav.schema import Fraction, NonNegative, NonNegativeInt, Range, checked
from hybridnav.types import RasterMap, Route

PROGRESS_INTERVAL = 0.05  # s between progress samples of an anytime planner
SAMPLES_LIMIT = "each sample is checked against the cost map in Python; more would not finish in a plan's budget"
ou.setLogLevel(ou.LOG_NONE)  # failures come back as Route reasons; OMPL's console chatter is noise
_seeded: list[int] = []


def _seed_once(seed: int) -> None:
    if not _seeded:
        ou.RNG.setSeed(int(seed) & 0x7FFFFFFF)
        _seeded.append(seed)


class CostIntegral(ob.OptimizationObjective):
    """∫ cost ds + λ·length along straight motions."""

    def __init__(self, si: ob.SpaceInformation, field: CostField, length_weight: float, goal: np.ndarray) -> None:
        super().__init__(si)
        self.field = field
        self.lam = length_weight
        self.h = field.min_cost + length_weight  # cheapest cost per metre: admissible heuristic scale
        self.gx, self.gy = float(goal[0]), float(goal[1])

    def segment(self, x0: float, y0: float, x1: float, y1: float) -> float:
        return self.field.segment_cost(x0, y0, x1, y1) + self.lam * math.hypot(x1 - x0, y1 - y0)

    def stateCost(self, s: ob.State) -> ob.Cost:
        r, c = self.field.cell(s[0], s[1])
        return ob.Cost(float(self.field.data[r, c]) + self.lam)

    def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:
        return ob.Cost(self.segment(s1[0], s1[1], s2[0], s2[1]))

    def motionCostHeuristic(self, s1: ob.State, s2: ob.State) -> ob.Cost:
        return ob.Cost(self.h * math.hypot(s1[0] - s2[0], s1[1] - s2[1]))

    def costToGo(self, s: ob.State, goal: ob.Goal) -> ob.Cost:
        return ob.Cost(self.h * math.hypot(s[0] - self.gx, s[1] - self.gy))


class _ExactMotionValidator(ob.MotionValidator):
    def __init__(self, si: ob.SpaceInformation, field: CostField) -> None:
        super().__init__(si)
        self.field = field

    def checkMotion(self, s1: ob.State, s2: ob.State, *last_valid: Any) -> bool:
        if last_valid:  # the (s1, s2, lastValid) overload: no planner used here calls it
            raise HybridnavError(
                "OMPL called checkMotion with lastValid, which this validator does not fill; "
                "use one of the registered ompl-* planners"
            )
        return self.field.segment_free(s1[0], s1[1], s2[0], s2[1])


@checked
class OMPLPlanner(GlobalPlanner):
    """Shared problem setup; subclasses pick the OMPL algorithm and its own parameters."""

    algorithm: ClassVar[str] = ""  # class name in ompl.geometric
    name: ClassVar[str] = ""  # registry name, for messages
    anytime: ClassVar[bool] = False  # solve() resumes the search, so it can run in progress slices

    def __init__(self, length_weight: NonNegative = 0.0, simplify: bool = True, seed: NonNegativeInt = 0) -> None:
        self.length_weight = float(length_weight)
        self.simplify = bool(simplify)
        self.seed = int(seed)
        self.last_stats: dict[str, Any] = {}

    def _configure(self, planner: Any) -> None:
        """Apply subclass parameters to the allocated OMPL planner."""

    # ------------------------------------------------------------------ plan

    def plan(self, cost: RasterMap, start: np.ndarray, goal: np.ndarray, time_budget: float) -> Route:
        t0 = time.perf_counter()
        self.last_stats = {
            "status": "Unknown status",
            "time": 0.0,
            "simplification_time": 0.0,
            "graph_states": 0,
            "progress": [],
        }
        if not time_budget > 0:
            raise HybridnavError(f"global_planner '{self.name}': time_budget must be > 0 s, got {time_budget}")
        field = CostField(cost, f"global_planner '{self.name}' cost map")
        start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        for label, p, status in (("start", start, "Invalid start"), ("goal", goal, "Invalid goal")):
            problem = field.endpoint_problem(label, p)
            if problem:
                self.last_stats["status"] = status
                return Route.none(problem, time.perf_counter() - t0)
        _seed_once(self.seed)

        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        span = max(field.x_max - field.x_min, field.y_max - field.y_min)
        bounds.setLow(0, field.x_min)
        bounds.setHigh(0, field.x_max - 1e-9 * span)
        bounds.setLow(1, field.y_min + 1e-9 * span)
        bounds.setHigh(1, field.y_max)
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: field.state_free(s[0], s[1]))
        si = ss.getSpaceInformation()
        validator = _ExactMotionValidator(si, field)
        si.setMotionValidator(validator)
        objective = CostIntegral(si, field, self.length_weight, goal)
        ss.setOptimizationObjective(objective)
        s_state, g_state = space.allocState(), space.allocState()
        s_state[0], s_state[1] = float(start[0]), float(start[1])
        g_state[0], g_state[1] = float(goal[0]), float(goal[1])
        ss.setStartAndGoalStates(s_state, g_state)
        planner = getattr(og, self.algorithm)(si)
        self._configure(planner)
        ss.setPlanner(planner)
        ss.setup()

        solve_t0 = time.perf_counter()
        reserve = 0.05 * time_budget if self.simplify else 0.0  # the simplifier's share of the budget
        # The budget bounds the search; the one-off numba start-up on a process's first plan (~1 s) and
        # the problem setup are outside it but inside the reported planning_time.
        waypoints, status = self._solve(ss, planner, objective, field, start, goal, time_budget - reserve)
        solve_time = time.perf_counter() - solve_t0
        self.last_stats.update(status=status, time=solve_time, graph_states=self._graph_states(planner, si))
        planner.clear()  # frees BIT*'s graph, which otherwise outlives the plan
        if waypoints is None:
            detail = "only an approximate solution, goal not reached" if status == "Approximate solution" else status
            reason = f"no route within the {time_budget:.3g} s budget ({detail})"
            return Route.none(reason, time.perf_counter() - t0)
        self.last_stats["raw_cost"] = route_objective(field, waypoints, self.length_weight)
        simp_t0 = time.perf_counter()
        if self.simplify:
            waypoints = self._simplify(ss, si, objective, waypoints, reserve)
        self.last_stats["simplification_time"] = time.perf_counter() - simp_t0
        total = route_objective(field, waypoints, self.length_weight)
        if not math.isfinite(total):  # never expected: every motion was validated; refuse rather than lie
            return Route.none("solution path failed the exact lethal-cell check", time.perf_counter() - t0)
        return Route(waypoints, True, f"{self.name}: {status}", total, time.perf_counter() - t0)

    def _solve(
        self,
        ss: og.SimpleSetup,
        planner: Any,
        objective: CostIntegral,
        field: CostField,
        start: np.ndarray,
        goal: np.ndarray,
        budget: float,
    ) -> tuple[np.ndarray | None, str]:
        t0 = time.perf_counter()
        deadline = t0 + max(budget, 1e-3)
        while True:
            remaining = max(deadline - time.perf_counter(), 1e-4)
            # Slices grow from 5 ms to PROGRESS_INTERVAL, so the first solution's time is resolved finely.
            slice_s = min(PROGRESS_INTERVAL, max(0.005, time.perf_counter() - t0), remaining)
            status = str(ss.solve(slice_s if self.anytime else remaining))
            xy = _path_xy(ss.getSolutionPath()) if ss.haveExactSolutionPath() else None
            if self.anytime or xy is not None:
                self._sample(time.perf_counter() - t0, field, xy, planner)
            if not self.anytime or time.perf_counter() >= deadline:
                break
        if xy is None:
            return None, "Approximate solution" if ss.haveSolutionPath() else status
        return xy, status

    def _sample(self, elapsed: float, field: CostField, xy: np.ndarray | None, planner: Any) -> None:
        """One progress sample: best cost on the planning map so far (inf before a solution), its route."""
        cost = route_objective(field, xy, self.length_weight) if xy is not None else math.inf
        iterations = int(planner.numIterations()) if hasattr(planner, "numIterations") else None
        self.last_stats["progress"].append(
            {"time": elapsed, "best cost": cost, "iterations": iterations, "waypoints": xy}
        )

    @staticmethod
    def _graph_states(planner: Any, si: ob.SpaceInformation) -> int:
        data = ob.PlannerData(si)
        planner.getPlannerData(data)
        return int(data.numVertices())

    def _simplify(
        self,
        ss: og.SimpleSetup,
        si: ob.SpaceInformation,
        objective: CostIntegral,
        waypoints: np.ndarray,
        max_time: float,
    ) -> np.ndarray:
        """Cost-aware shortcutting until it stops helping or `max_time` runs out; keeps the cheaper path."""
        path = og.PathGeometric(si)
        state = si.allocState()
        for x, y in waypoints:
            state[0], state[1] = float(x), float(y)
            path.append(state)
        simplifier = og.PathSimplifier(si, ss.getProblemDefinition().getGoal(), objective)
        before = path.cost(objective).value()
        deadline = time.perf_counter() + max_time
        while True:
            simplifier.partialShortcutPath(path)
            after = path.cost(objective).value()
            if after > before - 1e-9 * max(1.0, abs(before)):
                break
            before = after
            if time.perf_counter() >= deadline:
                break
        candidate = _path_xy(path)
        old = route_objective(objective.field, waypoints, objective.lam)
        new = route_objective(objective.field, candidate, objective.lam)
        return candidate if new <= old else waypoints


def route_objective(field: CostField, waypoints: np.ndarray, length_weight: float) -> float:
    """The planners' objective for a polyline: exact cost integral + λ·length (inf if it crosses a lethal cell)."""
    return field.path_cost(waypoints) + length_weight * path_length(waypoints)


def _path_xy(path: og.PathGeometric) -> np.ndarray:
    return np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())], dtype=np.float64)


# ---------------------------------------------------------------- the registered planners


@checked
class RRTStar(OMPLPlanner):
    """Asymptotically optimal tree; `max_edge` 0 keeps OMPL's default range (0.2 × map diagonal)."""

    algorithm, name, anytime = "RRTstar", "ompl-rrtstar", True

    def __init__(
        self,
        length_weight: NonNegative = 0.0,
        simplify: bool = True,
        seed: NonNegativeInt = 0,
        max_edge: Annotated[float, Range(ge=0.0, why="0: OMPL's default")] = 0.0,
        goal_bias: Fraction = 0.05,
    ) -> None:
        super().__init__(length_weight, simplify, seed)
        self.max_edge, self.goal_bias = float(max_edge), float(goal_bias)

    def _configure(self, planner: Any) -> None:
        if self.max_edge > 0:
            planner.setRange(self.max_edge)
        planner.setGoalBias(self.goal_bias)


class InformedRRTStar(RRTStar):
    """RRT* that samples only where a better route can still be (heuristic: cheapest cost × distance)."""

    algorithm, name = "InformedRRTstar", "ompl-informed-rrtstar"


@checked
class BITStar(OMPLPlanner):
    """Batch Informed Trees: ordered search over batches of informed samples."""

    algorithm, name, anytime = "BITstar", "ompl-bitstar", True

    def __init__(
        self,
        length_weight: NonNegative = 0.0,
        simplify: bool = True,
        seed: NonNegativeInt = 0,
        samples_per_batch: Annotated[int, Range(ge=1, le=1_000_000, why=SAMPLES_LIMIT)] = 100,
    ) -> None:
        super().__init__(length_weight, simplify, seed)
        self.samples_per_batch = int(samples_per_batch)

    @staticmethod
    def _graph_states(planner: Any, si: ob.SpaceInformation) -> int | None:
        """Not counted: with ompl 2.0.1, BIT*'s getPlannerData keeps the SpaceInformation, its state space
        and our motion validator alive forever (a leak per plan that nanobind lists at every exit)."""
        return None

    def _configure(self, planner: Any) -> None:
        planner.setSamplesPerBatch(self.samples_per_batch)
        # Graph pruning is off: with it, ompl 2.0.1's BIT* intermittently follows a pruned parent in
        # bestPathFromGoalToStart and segfaults (seen here; upstream ompl issues #949 and #1317).
        planner.setPruning(False)


@checked
class FMTStar(OMPLPlanner):
    """Fast Marching Tree over a fixed sample set (not anytime: more samples, better and slower routes)."""

    algorithm, name = "FMT", "ompl-fmtstar"

    def __init__(
        self,
        length_weight: NonNegative = 0.0,
        simplify: bool = True,
        seed: NonNegativeInt = 0,
        samples: Annotated[int, Range(ge=2, le=1_000_000, why=SAMPLES_LIMIT)] = 300,
        heuristics: bool = False,
    ) -> None:
        super().__init__(length_weight, simplify, seed)
        self.samples, self.heuristics = int(samples), bool(heuristics)

    def _configure(self, planner: Any) -> None:
        planner.setNumSamples(self.samples)
        planner.setHeuristics(self.heuristics)


@checked
class RRTConnect(OMPLPlanner):
    """Bidirectional RRT: fast first feasible route, no optimisation (the simplifier still lowers cost)."""

    algorithm, name = "RRTConnect", "ompl-rrtconnect"

    def __init__(
        self,
        length_weight: NonNegative = 0.0,
        simplify: bool = True,
        seed: NonNegativeInt = 0,
        max_edge: Annotated[float, Range(ge=0.0, why="0: OMPL's default")] = 0.0,
    ) -> None:
        super().__init__(length_weight, simplify, seed)
        self.max_edge = float(max_edge)

    def _configure(self, planner: Any) -> None:
        if self.max_edge > 0:
            planner.setRange(self.max_edge)
