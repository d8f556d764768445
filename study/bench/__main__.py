"""``python -m study.bench``: see :mod:`study.bench`."""

from study.bench import main

raise SystemExit(main())
