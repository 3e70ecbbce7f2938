"""Trainer and checkpoints shared by every learned model."""
