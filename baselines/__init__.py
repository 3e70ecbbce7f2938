"""Every local planner the paper's LBPM is compared against, in nine modules.

Learned baselines, trained on the same data as LBPM and scored the same way (Table I, the closed loop):
`gnm` (GNM), `viking` (ViKiNG), `vint` (ViNT) and `nomad` (NoMaD), sharing their heads and token helpers with
LBPM through hybridnav.models. Classical local planners, with no training: `dwa` (a dynamic window on a
depth-camera costmap, built by `local_costmap` with the elevation checks of `terrain_checks`), `dwa_oracle`
(the same DWA on the world's true traversability: the ceiling agent's planner) and `arcs` (`arc-fan`, fixed
constant-curvature candidates). docs/classical.md explains the classical rows, docs/training-and-table1.md the
learned ones.
"""
