"""A fleet on Eclipse Zenoh: gateway processes anywhere publish their robots, terminals anywhere
see them all (docs/fleet.md).

* :mod:`backend.fleet.keys` — the key-expression layout ``mirrorscan/<fleet>/<robot>/…``;
* :mod:`backend.fleet.codec` — the compact binary point encoding and the JSON documents;
* :mod:`backend.fleet.config` — the fleet file (TOML) and the Zenoh configuration;
* :mod:`backend.fleet.gateway` — ``mirrorscan-gateway``: serves a fleet file's robots;
* :mod:`backend.fleet.client` — the terminal side: ``zenoh://`` robots as sessions.

Zenoh (``pip install mirrorscan[fleet]``) is imported only by the gateway and the client.
"""
