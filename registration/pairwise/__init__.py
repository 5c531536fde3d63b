"""Pairwise registration."""
