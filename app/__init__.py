"""mirrorscan: app."""
