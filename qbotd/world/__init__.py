"""The fake world: faithful differential-drive kinematics, a room with obstacles, robots, a
scripted target, and a synthetic Kinect.  Pure simulation (no asyncio, no sockets) so that the
fake driver, ``qbotd sim`` and the tests all run the same physics; ``server`` shares one world
between processes over ZeroMQ.
"""
