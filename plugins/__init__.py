"""The built-in plugins of the core: wind, no-fly zones, loss of control, ground risk, battery.

Each module is a BlueSky-style plugin (``init_plugin()``). What a plugin is, how the core finds and loads
it by name, and the part of the core a plugin may use: :mod:`sim_server.core.plugin_api` and
docs/design.md, "The core's public surface". The plugins import the core only through that module.
"""
