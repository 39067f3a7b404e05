"""Figures (matplotlib) and recordings."""
