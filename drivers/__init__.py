"""Drivers: the only code that talks to hardware (QBot2: Kobuki base + Kinect) or to the fake world.

Installed as ``qbotd.drivers``.  ``contracts`` holds the capability interfaces every driver
implements; ``registry`` finds drivers through the ``qbotd.drivers`` entry-point group.
"""
