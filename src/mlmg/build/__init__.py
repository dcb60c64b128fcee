"""Graph build: distances, transitions, per-layer graphs, OMS."""
