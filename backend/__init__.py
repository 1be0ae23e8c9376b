"""mirrorscan: backend."""
