"""mirrorscan: backend/links."""
