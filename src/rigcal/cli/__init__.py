"""The ``rigcal`` command line (``rigcal --help``); :data:`app` is the Typer application, :func:`main`
the console-script entry point.  Built on the public library: no module outside ``cli`` imports it."""

from rigcal.cli.app import app, expand_multi_value_options, main

__all__ = ["app", "main", "expand_multi_value_options"]
