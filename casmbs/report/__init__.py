"""Figures and reports. The only package that imports matplotlib."""
