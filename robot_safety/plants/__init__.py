"""Plants driven along the contact normal: the 1-D point mass and the 7-DoF Panda."""
