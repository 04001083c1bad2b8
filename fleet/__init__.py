"""The world and its orchestration."""
