"""The top layer: the ``telesurg`` command line (demo, later leaderboard and reproduction)."""
