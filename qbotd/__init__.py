"""qbotd: the per-robot daemon that makes a QBot2 fleet find, follow and encircle a ball.

Data flows one way: ``qbotd.drivers`` (sensors) → ``qbotd.perception`` → ``qbotd.estimation``
→ ``qbotd.behaviors`` → ``qbotd.drivers`` (actuation).  The rest of ``qbotd`` wires it together.
"""

__version__ = "0.1.0"
