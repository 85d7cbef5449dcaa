"""``python -m tolid ...`` (what ``torchrun -m tolid pretrain ...`` runs)."""

import sys

from .cli import main

sys.exit(main())
