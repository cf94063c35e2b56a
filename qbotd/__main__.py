"""``python -m qbotd`` is the ``qbotd`` command."""

from qbotd.cli import main

raise SystemExit(main())
