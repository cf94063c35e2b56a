"""qbotd: the per-robot daemon that makes a QBot2 fleet find, follow and encircle a ball.

Data flows one way: ``qbotd.drivers`` (sensors) → ``qbotd.perception`` → ``qbotd.estimation``
→ ``qbotd.behaviors`` → ``qbotd.drivers`` (actuation), speaking the shared vocabulary of
``qbotd.core``.  The rest of ``qbotd`` wires it together; the layers are a checked contract
(``[tool.importlinter]`` in pyproject.toml, docs/architecture.md "Layers").
"""

__version__ = "0.1.0"
