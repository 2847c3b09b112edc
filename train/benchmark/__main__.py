"""``python -m train.benchmark``: the same as ``hmrc benchmark``."""

import sys

from train.benchmark.cli import main

if __name__ == "__main__":
    sys.exit(main())
