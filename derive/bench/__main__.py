"""python -m derive.bench: run the benchmark (see derive.bench.run)."""

import sys

from .run import main

sys.exit(main())
