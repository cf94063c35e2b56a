"""The fake world's I/O edges: everything that serves a :class:`~qbotd.world.world.World` to
other processes or speaks hardware protocols on its behalf.

``server``/``client``/``wire`` share one world over ZeroMQ (``qbotd world``); ``kobuki_pty`` is a
Kobuki on a pseudo-terminal for the real serial driver; ``fakenect`` writes recordings that
libfreenect's fakenect replays.  ``qbotd.world`` itself stays pure physics.
"""
