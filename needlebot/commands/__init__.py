"""Subcommands of the ``needlebot`` command line, one module each."""
