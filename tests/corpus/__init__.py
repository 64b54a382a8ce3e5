"""The project's corpus of malformed and adversarial inputs (issue 11): every reader, every command.

A case is a small edit of a pristine set of valid inputs (:func:`build_base`) and one command line.
:mod:`tests.test_corpus` runs each case in this process, in a copy of the pristine folder, and asserts
what a user relies on:

* the exit code the case gives (2 for bad input, 0 for input that is accepted with a warning);
* a refused case prints exactly one line on stderr, ``error: ...``, that names the file (or option)
  at fault and says what was wrong (``says``); no traceback (the runner lets exceptions through);
* nothing is written, replaced or left behind: the folder holds byte for byte what it held before,
  except for the outputs an accepted case is expected to write;
* it ends within 60 s.

The cases are grouped by what they attack (:data:`GROUPS`): the ``.pts`` reader, result JSON, each
model format, robot pose files, images and pattern specs, option values, output paths.
"""
