"""Subcommands of the ``edgeparts`` command line, one module each."""
