"""Run time: the layered controller (one character) and the crowd (many, stepped together), the
local search, blending, the pose kernels, foot locking, splicing, steering goals and quality
metrics."""
