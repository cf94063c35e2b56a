"""Wire codecs of the QBot2's hardware, shared by the driver and the simulator.

``kobuki`` is the Kobuki base's serial protocol (framing, commands, feedback packets); ``kinect``
is the Kinect v1's depth encoding (the one disparity model).  Pure byte/array transforms: no I/O.
"""
