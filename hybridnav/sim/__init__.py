"""Simulated outdoor world (MuJoCo)."""
