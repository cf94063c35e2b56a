"""Behaviors: control laws and what each mode does, as pure functions and classes.

State and time in, commands out; no asyncio, no I/O.  Installed as ``qbotd.behaviors``.
"""
