"""Experiments built from the layers below: the demo, the paper reproduction, seed sweeps, figures and reports."""
