"""Trackers that turn paths into velocity commands."""
