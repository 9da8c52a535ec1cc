"""Experiment scripts of issue 8 (the paper's Tables II and III, Figs. 5-6)."""
