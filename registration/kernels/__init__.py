"""Compiled inner loops and the compiled back ends."""
