"""The probabilistic patch-based EM mesh tracker (Cagniart, Boyer, Ilic, ECCV 2010).

Pure arrays in, arrays out: knows nothing of cameras or files. Entry points: ``Tracker`` (one
sequence, one frame at a time), ``track_sequence`` (a generator over frames), ``TrackConfig``,
``Reference`` and the reference builders in ``track.reference``.
"""

from mvtrack.track.config import TrackConfig
from mvtrack.track.deform import Motions
from mvtrack.track.em import FrameResult, Tracker, track_sequence
from mvtrack.track.mesh import Reference

__all__ = ["FrameResult", "Motions", "Reference", "TrackConfig", "Tracker", "track_sequence"]
