"""Figures and video (matplotlib on Figure objects, Agg: no display needed)."""
