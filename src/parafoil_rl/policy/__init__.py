"""Trained policies: networks, checkpoints, loading the shipped and committed planners, ONNX export."""
