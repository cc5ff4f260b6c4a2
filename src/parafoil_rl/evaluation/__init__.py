"""Evaluation: batch rollouts, unavoidable-start labels, the paper's metrics, the evaluate command."""
