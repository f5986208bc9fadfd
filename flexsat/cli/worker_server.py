"""The first module the fork server of a campaign's local workers imports
(:func:`flexsat.cli.campaign.start_worker_server`); imported for its effect there, and nowhere else.

From here on SIGINT is ignored in the server and in every worker forked from it: a Ctrl-C reaches every
process of the terminal's group, and it is the command's alone to handle (it closes the cluster, which
ends the workers). Raised in a starting worker, the KeyboardInterrupt could hang its asyncio shutdown;
raised in the server mid-import, it would have Dask start another server. The workers also get the
command's collector thresholds (:data:`flexsat.cli.GC_THRESHOLDS`), which a fork of the command had.
"""

import gc
import signal

from . import GC_THRESHOLDS

signal.signal(signal.SIGINT, signal.SIG_IGN)
gc.set_threshold(*GC_THRESHOLDS)
