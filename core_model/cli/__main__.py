"""`python -m core_model.cli` (what torchrun runs) is the `tdu` command."""

import sys

from . import main

sys.exit(main())
