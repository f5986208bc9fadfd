"""The command line (``flexsat``)."""

#: The console command's cyclic garbage collector (:func:`script`): a young generation of 100,000 objects instead of
#: Python's 700, set before the imports (a warm 15 s `flexsat simulate` spent 22 ms of its ~0.45 s in 58 young and
#: 5 middle collections, most during the imports; a campaign's local workers get it too,
#: :mod:`flexsat.cli.worker_server`: ~0.4 ms a run).
GC_THRESHOLDS = (100_000, 50, 100)


def script() -> None:
    """The ``flexsat`` console command and ``python -m flexsat``: the collector's thresholds
    (:data:`GC_THRESHOLDS`), then :func:`flexsat.cli.main.script`, whose exit status ends the process through
    :class:`_Exit` once every exit handler has run. It owns the process it runs in (a program calls
    :func:`flexsat.cli.main.main` instead)."""
    import atexit
    import gc

    gc.set_threshold(*GC_THRESHOLDS)
    end = _Exit()
    atexit.register(end)  # the first registered: called last, after the handlers of everything imported later
    from .main import script as command

    try:
        command()
    except SystemExit as exc:
        end.status = exc.code
        raise


class _Exit:
    """The command's last exit handler: with the command's exit status known (it returned and raised
    ``SystemExit`` with an int), the standard streams are flushed and the process ends with that status,
    without the interpreter's teardown of every module and object (~0.3 s after a campaign, which has
    imported Dask, matplotlib and scipy). By then the command has committed or discarded its outputs and
    closed its files, its threads have been joined, and every other exit handler (multiprocessing's, Dask's,
    logging's, the weak-reference finalizers) has run. Anything else (an exception escaping the command)
    leaves the interpreter's own exit as it is."""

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
        os._exit(status)
