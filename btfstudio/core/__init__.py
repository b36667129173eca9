"""Pure computation over arrays. Never imports Qt or OpenGL (checked by tests/test_rooms.py)."""
