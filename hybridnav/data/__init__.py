"""Dataset formats, readers, writers, sample index and labels."""
