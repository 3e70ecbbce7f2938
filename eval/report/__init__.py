"""What the harness shows: the closed-loop report (`hybridnav eval report DIR --out DIR`; write.py says what it
holds), its paired comparisons, and every PNG the harness draws (plots.py; map_pictures.py for `eval map`)."""

from hybridnav.eval.report.comparisons import Report
from hybridnav.eval.report.grouping import agent_class
from hybridnav.eval.report.write import write_report

__all__ = ["Report", "agent_class", "write_report"]
