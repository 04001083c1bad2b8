"""Telemetry at the edges: plots now; MCAP recording and Rerun replay come later."""
