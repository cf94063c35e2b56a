"""The QBot2 driver: Kobuki base over serial, Kinect v1 through libfreenect."""
