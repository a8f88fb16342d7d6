"""Evaluation: the paper's protocol (N traffic days, shared seeds), its tables and figures; the results document
itself, with its bootstrapped summaries, is :mod:`sim_server.summary`."""
