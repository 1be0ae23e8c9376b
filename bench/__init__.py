"""mirrorscan: bench."""
