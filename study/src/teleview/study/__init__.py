"""Seed 000's usability study: its tasks, simulated operators, and the report."""
