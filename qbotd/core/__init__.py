"""The ground floor: the vocabulary every step of qbotd shares, below all of them.

Robot data types (``robot``), commands (``commands``), wheel kinematics and acceleration limiting
(``kinematics``), observations (``observation``), estimate views (``views``), geometry
(``geometry``), the camera model (``camera``), TOML loading (``toml``), the error root
(``errors``), logging and NaN-safe JSON.  Nothing here imports any other part of qbotd, so every
layer above can use it without import loops (the ``layers`` contract in pyproject.toml).
"""
