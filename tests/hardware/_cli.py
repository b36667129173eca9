"""Running the ``btfstudio`` command line in a child process, for crash tests (a test helper: it lives in
tests/, so that no package room imports the CLI)."""
import os


def run_cli_quietly(argv) -> None:
    """Run ``btfstudio ARGV`` with stdout/stderr to /dev/null and exit with its status (a process target for
    crash tests: the process is meant to be killed)."""
    from btfstudio.cli import main
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    os._exit(main(list(argv)))
