"""BTF Studio: a measurement-to-model workstation for Bidirectional Texture Functions."""
__version__ = "0.1.0"


def self_command() -> list:
    """The command line that runs ``btfstudio`` itself in a child process: ``[python, "-m", "btfstudio"]``, or
    in a frozen bundle (PyInstaller), where there is no Python to run ``-m`` with, the bundle's executable."""
    import sys
    if getattr(sys, "frozen", False):
        return [sys.executable]
    return [sys.executable, "-m", "btfstudio"]
