"""User-facing errors.

Every problem a user can cause (bad file, bad box, bad video) is raised as an
:class:`EttrackError` subclass with a message meant for a person. The CLIs catch
this one base class, print the message and exit non-zero, so no user ever sees
a traceback for their own input.
"""

from __future__ import annotations


class EttrackError(Exception):
    """Base class of every error whose message is meant for the user."""

    exit_code = 2


class InputError(EttrackError):
    """A file, folder, camera or value given by the user is unusable."""


class ModelFileError(EttrackError):
    """An ONNX file or manifest is missing, corrupt or inconsistent."""


class BoxError(InputError):
    """A bounding box is malformed, empty or outside the frame."""


class MissingExtraError(InputError):
    """A feature needs an optional package (an extra) that is not installed; the message names the extra."""
