"""``python -m benchmarks.compare``: see :mod:`benchmarks.compare`."""

from benchmarks.compare import main

raise SystemExit(main())
