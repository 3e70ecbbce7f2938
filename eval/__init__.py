"""Offline metrics, closed-loop scenarios, sweeps, result store, reports and recordings."""
