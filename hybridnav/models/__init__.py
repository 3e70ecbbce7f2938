"""Learned models: backbone, LBPM, GBPM, VIB."""
