"""``qbotd.defaults``: the default ``robot.toml``, ``fleet.toml`` and ``scenarios/*.toml``.

This folder is the source of the defaults and ships inside the wheel as package data (see
``[tool.setuptools]`` in ``pyproject.toml``); code reads it through
:mod:`qbotd.core.defaults`, never by a path relative to a module.  ``qbotd config init DIR``
copies it for editing.
"""
