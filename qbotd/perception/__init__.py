"""Perception: pure processing of RGB-D frames into target observations and obstacle reports.

No asyncio, no sockets, no drivers: the daemon, ``qbotd vision …``, replay and the simulator all
call the very same functions.
"""
