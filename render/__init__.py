"""Renderers (Mitsuba 3 thin lens, noise-free reference) and dataset I/O."""
