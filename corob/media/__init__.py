"""Pictures and sound of a run: the clicks and footsteps (``sonify``), rendered videos with their
sound track (``video``) and a duet on film (``duet_video``).

Built on :mod:`corob.sim`; rendering needs a GL backend (EGL or OSMesa) and says so when it is missing.
"""

__all__ = ["sonify", "video", "duet_video"]
