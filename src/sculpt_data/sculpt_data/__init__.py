"""Dataset tooling."""
