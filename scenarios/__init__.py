"""Shipped scenario files (TOML), package data; see fleet.scenario for the format."""
