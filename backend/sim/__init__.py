"""mirrorscan: backend/sim."""
