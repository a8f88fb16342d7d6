"""The traffic viewer: a live map in the browser for a running sim (over zenoh) or a recording.

``scene`` turns a scenario, a config and a seed into what is drawn under the traffic (vertiports, corridors,
hazard fields and their reach, the population raster); it is pure (core + plugins, no zenoh) and is shared
with the envs' ``render_mode`` (``agent_client.envs.render``). ``feed`` turns frames, events and clocks into
the small JSON messages the page draws; ``live`` and ``player`` are the two sources (zenoh, a recording);
``server`` is the HTTP server (stdlib) that serves the page from ``static/`` and pushes the messages by
Server-Sent Events. See docs/view.md.

Importing this package imports nothing heavy; zenoh is imported only by ``live``.
"""
