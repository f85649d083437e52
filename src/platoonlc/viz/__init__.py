"""Plots of runs: CAV states over time (Fig. 3 bottom) and bird's-eye snapshots (Fig. 3 top)."""

from platoonlc.viz.plots import plot_snapshots, plot_states

__all__ = ["plot_snapshots", "plot_states"]
