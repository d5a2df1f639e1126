"""fstdyn.generated."""
