"""mirrorscan: widgets."""
