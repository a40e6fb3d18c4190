"""Stopy's engine: motions, BVH, interpolation of example steps and walk synthesis (numpy/scipy only)."""
