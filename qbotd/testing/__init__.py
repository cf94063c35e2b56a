"""Helpers for testing qbotd and code built on it — qbotd's own tests import them from here, and
so can a third-party driver's (``pip install qbotd[test]``: they use pytest).

- :mod:`~qbotd.testing.conformance`: ``check_driver`` runs a driver through the contract the
  daemon relies on (start, limits, velocity and stop, odometry, safety, battery, camera frames,
  idempotent close) and says precisely what is wrong;
- :mod:`~qbotd.testing.daemon`: an in-process daemon on the fake driver in a scenario world;
- :mod:`~qbotd.testing.scenarios`, :mod:`~qbotd.testing.vision`: scenarios, frames and pipelines
  built from Python data;
- :mod:`~qbotd.testing.mesh`, :mod:`~qbotd.testing.fleet`: fleet files on free loopback ports,
  standalone mesh processes, the configured fleet settings;
- :mod:`~qbotd.testing.cli`: the real ``qbotd`` command in a subprocess;
- :mod:`~qbotd.testing.checkout`: the source checkout and the shared data next to it.

The one convention of qbotd's test suite: shared helpers are imported from this package; pytest
fixtures live only in ``conftest.py`` files; tests never import each other or edit ``sys.path``.
"""
