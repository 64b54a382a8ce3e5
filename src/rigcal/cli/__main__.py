"""``python -m rigcal.cli``: the ``rigcal`` command."""

from rigcal.cli.app import main

main()
