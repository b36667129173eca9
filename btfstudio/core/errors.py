"""Exception types of BTF Studio.

Every error raised for bad input names the file or device, what was expected and what was found,
so an operator can act on it without reading a traceback.
"""
from __future__ import annotations

import os


class BTFStudioError(Exception):
    """Base class of all errors raised on purpose by BTF Studio.

    Errors pickle with their attributes (``source``, ``expected``, ``found``...), whatever their
    ``__init__`` takes: a batch task's error crosses processes and machines and must arrive whole.
    """

    def __reduce__(self):
        return (_rebuild, (type(self), self.args, dict(self.__dict__)))


def _rebuild(cls, args, state):
    obj = cls.__new__(cls)
    Exception.__init__(obj, *args)
    obj.__dict__.update(state)
    return obj


class InputError(BTFStudioError):
    """A file, folder or argument is not what was expected.

    Parameters
    ----------
    source : str or os.PathLike
        The file, folder, device or argument at fault.
    expected : str
        What was expected there.
    found : str
        What was found instead.
    """

    def __init__(self, source, expected: str, found: str):
        self.source = os.fspath(source) if isinstance(source, os.PathLike) else str(source)
        self.expected = expected
        self.found = found
        super().__init__(f"{self.source}: expected {expected}, found {found}")



class FormatError(InputError):
    """A file in a BTF exchange format (UTIA, UBO2003, UBO2014, ...) is malformed or hostile."""


class DatasetError(InputError):
    """A BTF Studio dataset on disk is missing, inconsistent or asked for something it lacks."""


class DeviceError(BTFStudioError):
    """A device (real or simulated) failed, timed out or answered something unexpected."""

    def __init__(self, device: str, expected: str, found: str):
        self.device = device
        self.expected = expected
        self.found = found
        super().__init__(f"{device}: expected {expected}, found {found}")


class Cancelled(BTFStudioError):
    """A long computation was cancelled by its caller."""


class NumericalWarning(UserWarning):
    """A computation met ill-conditioned input (grazing angles, black or saturated pixels, ...)
    and returned a finite but degraded result."""


class ColourEncodingWarning(UserWarning):
    """Image data was declared with an unlikely colour encoding (8-bit data declared linear, ...)."""
