"""fstdyn.generator."""
