"""BTF Studio: a measurement-to-model workstation for Bidirectional Texture Functions."""
__version__ = "0.1.0"
