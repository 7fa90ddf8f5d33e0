"""The ground station: attitude history, prediction and compositing, evaluation."""
