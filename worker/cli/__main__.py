"""``python -m worker.cli``: the ``empc`` console script."""

from worker.cli.main import main

raise SystemExit(main())
