"""The command line (``flexsat``)."""

#: The console command's cyclic garbage collector (:func:`script`): a young generation of 100,000 objects instead of
#: Python's 700, set before the imports (a warm 15 s `flexsat simulate` spent 22 ms of its ~0.45 s in 58 young and
#: 5 middle collections, most during the imports; a campaign's local workers get it too,
#: :mod:`flexsat.cli.worker_server`: ~0.4 ms a run).
GC_THRESHOLDS = (100_000, 50, 100)


def script() -> None:
    """The ``flexsat`` console command and ``python -m flexsat``: the collector's thresholds
    (:data:`GC_THRESHOLDS`), then :func:`flexsat.cli.main.script`."""
    import gc

    gc.set_threshold(*GC_THRESHOLDS)
    from .main import script as command

    command()
