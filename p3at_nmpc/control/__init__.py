"""Tracking controllers of paper section III.B and IV.B: the NMPC and the DFL law."""
