"""The console command's Ctrl-C before the command's own handling begins (:func:`flexsat.cli.console`): the one
line and status 130 at once. Its own module, small and importing only ``os``, so that the console entry takes
SIGINT before any heavy import and :mod:`flexsat.cli.main` hands it back without importing the package."""

#: The one line a Ctrl-C (or SIGTERM) prints, wherever it lands (:func:`flexsat.cli.main.main` prints it too).
INTERRUPTED = "flexsat: interrupted"
#: The exit status of an interrupted command (128 + SIGINT, as a shell reports a Ctrl-C).
INTERRUPTED_STATUS = 130


def interrupted_early(signum=None, frame=None) -> None:
    """The console command's SIGINT handler until the command's own handling begins (:func:`flexsat.cli.console`):
    the one line on stderr, and the process ends with status 130 at once, without exit handlers (nothing has
    been written, nothing started)."""
    import os

    say_interrupted()
    os._exit(INTERRUPTED_STATUS)


def say_interrupted() -> None:
    """The one line (:data:`INTERRUPTED`), written straight to file descriptor 2 (no buffer a signal could cut)."""
    import os

    try:
        os.write(2, (INTERRUPTED + "\n").encode())
    except OSError:  # stderr closed or its reader gone: nothing to tell
        pass
