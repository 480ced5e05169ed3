"""``python -m telesurg``: the ``telesurg`` command (:func:`telesurg.cli.main`)."""

import sys

from telesurg.cli import main

sys.exit(main())
