"""aamcm simulator: the pure simulation core (``sim_server.core``) and the zenoh server shell around it."""

__version__ = "0.2.0"
