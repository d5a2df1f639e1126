"""fstdyn.runtime."""
