"""Evaluation of policies in the simulated cell, the demo and the soak test."""
