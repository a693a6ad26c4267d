"""Variational mesh restoration (thesis ch. 2)."""
