"""Baseline local models trained on the same data: GNM and ViKiNG."""
