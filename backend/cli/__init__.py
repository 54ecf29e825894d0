"""The ``hullscan`` command line."""
