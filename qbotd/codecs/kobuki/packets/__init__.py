"""One module per Kobuki feedback sub-payload (as kobuki_core's ``packets/``): its dataclass,
``decode(data)`` and ``encode(packet)``."""
