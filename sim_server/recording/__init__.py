"""Recording and evidence (docs/recording.md): MCAP recordings of a sim's key space and what is made from them.

- :class:`Recorder` (``writer``): write wire samples into a chunked MCAP file.
- :func:`read_recording` (``reader``): read one back, tolerating a truncated file.
- ``verify``: re-simulate a recording with the core and compare every frame.
- ``export``: per-aircraft CSV, GeoJSON tracks, BlueSky ``.scn``.
- ``report``: the metrics table and figures from a recording alone.
- ``synthetic``: an in-process stand-in for the server (tests, examples).
- ``live``: the zenoh side (``aamcm record`` / ``aamcm replay``).

The file layout is described in ``layout`` and ``docs/recording.md``.
"""

from .reader import RecordedMessage, Recording, read_recording
from .writer import Recorder, RecordingError, check_writable

__all__ = ["RecordedMessage", "Recorder", "Recording", "RecordingError", "check_writable", "read_recording"]
