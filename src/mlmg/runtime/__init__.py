"""Run time: the layered controller, search, blending, splicing and quality metrics."""
