"""The fleet wing above the daemon: the mesh as a daemon component (``component``) and the glue
between the mesh's wire messages and the estimation filters (``knowledge``).

``qbotd.mesh`` is transport only, ``qbotd.estimation`` pure filters; this package joins them for
one robot's daemon.
"""
