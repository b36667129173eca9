"""The stages of the trade sweep, one module each (importing this package registers them all)."""
from . import photometric, rectify, reflectance, segment, mrf  # noqa: F401

#: stage names in the order the bench runs them
ORDER = ("rectify", "photometric", "segment", "reflectance", "mrf")
