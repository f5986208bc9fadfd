"""The command line (``flexsat``)."""

#: The console command's cyclic garbage collector (:func:`script`): a young generation of 100,000 objects instead of
#: Python's 700, set before the imports (a warm 15 s `flexsat simulate` spent 22 ms of its ~0.45 s in 58 young and
#: 5 middle collections, most during the imports; a campaign's local workers get it too,
#: :mod:`flexsat.cli.worker_server`: ~0.4 ms a run).
GC_THRESHOLDS = (100_000, 50, 100)


def console() -> None:
    """The ``flexsat`` console command and ``python -m flexsat``, which own their process: :func:`script`, the
    process then ended with the command's status by :class:`_Exit` once every other exit handler has run (not
    when a handler was registered before, e.g. under ``coverage run``: then Python's own exit).

    A Ctrl-C is one line and status 130 at any instant from here on: first thing, :func:`.interrupt.interrupted_early`
    takes SIGINT (unless the process was started with it ignored), so a Ctrl-C during the imports (~0.35 s of
    numpy, scipy, casadi, Dask, in which a KeyboardInterrupt printed its traceback from wherever it landed, or
    was lost in an import's callback) ends the process at once: nothing is written yet. The command hands
    SIGINT back to Python's KeyboardInterrupt where its own handling begins (:func:`flexsat.cli.main.main`),
    and a KeyboardInterrupt that still escapes it (one landing after the command returned) is the same line."""
    try:
        import signal

        from .interrupt import INTERRUPTED_STATUS, interrupted_early, say_interrupted

        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, interrupted_early)
        import atexit

        end = None
        if getattr(atexit, "_ncallbacks", lambda: 1)() == 0:  # the first handler: called last
            end = _Exit()
            atexit.register(end)
        try:
            script()
        except SystemExit as exc:
            if end is not None:
                end.status = exc.code
            raise
        except KeyboardInterrupt:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C cannot cut the line short
            if end is not None:
                end.status = INTERRUPTED_STATUS
            say_interrupted()
            raise SystemExit(INTERRUPTED_STATUS) from None
    except KeyboardInterrupt:  # before the handler was set (the first instructions here)
        from .interrupt import interrupted_early

        interrupted_early()


def script() -> None:
    """The command line: the collector's thresholds (:data:`GC_THRESHOLDS`), then
    :func:`flexsat.cli.main.script` (it raises ``SystemExit`` with the command's status)."""
    import gc

    gc.set_threshold(*GC_THRESHOLDS)
    from .main import script as command

    command()


class _Exit:
    """The console command's last exit handler (:func:`console`): with the command's exit status known (an int,
    or None), the C and Python standard streams are flushed and the process ends with that status, without the
    interpreter's teardown of every module and object (~0.3 s after a campaign, which has imported Dask,
    matplotlib and scipy). By then the command has committed or discarded its outputs and closed its files,
    its threads have been joined, and every other exit handler (multiprocessing's, Dask's, logging's, the
    weak-reference finalizers) has run. Anything else (an exception escaping the command) leaves the
    interpreter's own exit as it is."""

    def __init__(self) -> None:
        self.status = "unset"

    def __call__(self) -> None:
        import os
        import sys

        status = 0 if self.status is None else self.status
        if type(status) is not int:
            return
        for stream in (sys.stdout, sys.stderr):
            if stream is None or stream.closed:  # main() closes stderr when its reader has gone
                continue
            try:
                stream.flush()
            except BrokenPipeError:  # the reader went away (`| head`): not an error of ours, as in main()
                pass
            except (OSError, ValueError):  # e.g. a full disk: Python's own exit says 120
                status = status or 120
        try:  # what C libraries wrote with stdio (the interpreter's exit would flush it too)
            import ctypes

            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError, TypeError):  # no C library by that name (Windows)
            pass
        os._exit(status)
