"""`hybridnav bench planners`: OMPL's benchmark database for Planner Arena, outcome tables and time-budget sweeps.

It sits with the harness because it measures planners on the world's maps, as the episodes do.
"""

# The global planners a benchmark compares unless --planners says otherwise; here so that the CLI can offer them
# without importing the benchmark.
DEFAULT_PLANNERS = [
    "grid-astar",
    "ompl-rrtstar",
    "ompl-informed-rrtstar",
    "ompl-bitstar",
    "ompl-prmstar",
    "ompl-fmtstar",
    "ompl-rrtconnect",
]
