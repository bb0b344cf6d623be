"""Perception: the simulated laser scanner, and what is extracted and tracked in its scans."""
