"""Planners: trained policies (loader for the shipped zoo), optimal control, a guidance law."""
