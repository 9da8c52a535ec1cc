"""mjx_loco: massively parallel visual locomotion on procedural terrain in MJX."""

__version__ = "0.1.0"
