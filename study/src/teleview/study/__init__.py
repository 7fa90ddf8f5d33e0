"""The paper's usability study: its tasks, simulated operators, and the report."""
