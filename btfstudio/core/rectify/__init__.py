"""Rectification: raw decoding, holder detection, frame warp, batch over a capture session, the simulator's raw renderer."""
