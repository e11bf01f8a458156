"""Example scripts: small behaviours showing how to write your own (not the paper's controller)."""
