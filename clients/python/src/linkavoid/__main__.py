"""`python -m linkavoid`: the `linkavoid` command."""

import sys

from linkavoid.cli import main

sys.exit(main())
