"""State estimators of paper section III.A: the EKF and the MHE."""
