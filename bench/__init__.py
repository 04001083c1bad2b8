"""Benchmarks (not tests): `make bench` runs them all; each prints ratios measured in one run."""
