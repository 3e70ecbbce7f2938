"""Cost maps, global planners (OMPL and grid reference) and candidate selectors."""
