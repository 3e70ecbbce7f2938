"""Evaluation by job: closed_loop/ (sweeps), offline/ (Table I, maps, replay), report/ (tables and plots from a
sweep), planner_benchmark/; the statistics, table formats and checkpoint provenance they share sit here."""
