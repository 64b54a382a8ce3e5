"""The one exception of the detection stage: :class:`DetectionError`.

Raised only for an image that cannot be used at all (missing, unreadable, corrupt, empty file).
A readable image in which the target is not found is *not* an error: the detectors return a
:class:`~rigcal.detect.detection.Detection` with 0 points and a message saying why.
"""

from __future__ import annotations

import re

from rigcal.errors import InputError


class DetectionError(InputError):
    """An image that cannot be used; ``str(e)`` is one line naming the file."""

    def __init__(self, message: str, path: str | None = None) -> None:
        self.message = re.sub(r"\s*[\r\n]+\s*", " ", str(message)).strip()
        self.path = None if path is None else str(path)
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):  # picklable across dask workers despite the extra argument
        return (type(self), (self.message, self.path), self.__dict__)
