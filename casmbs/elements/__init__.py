"""Finite elements: one small module each."""
