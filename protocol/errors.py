"""The root of aamcm's exception hierarchy.

It lives in the bottom layer so that the wire's :class:`protocol.reasons.ProtocolError` and the core's errors
(:mod:`sim_server.core.errors`) share one base without the wire importing the core.
"""

from __future__ import annotations


class AamcmError(Exception):
    """Base of every error raised by aamcm on purpose."""
