"""The paper's pipeline end to end from Python: `reproduce("quick", out)` is what `hybridnav reproduce` calls.

plans.py holds the plans and the experiment each runs; stage_log.py the resumable record of stages;
pipeline.py the order the stages run in.
"""
