"""Stand-ins for a batch's per-mesh run, in a module with no heavy imports: the batch's worker
processes start fresh (forkserver) and import the function they run by name."""

import os
import signal


def dies_on_bad(command, source, target, flags, threads, capture=True):
    """The mesh named ``bad`` kills its worker process, as the kernel's OOM killer would; the
    others are rows."""
    if source == "bad":
        os.kill(os.getpid(), signal.SIGKILL)
    return {"input": source, "out": target, "seconds": 0.0, "status": "ok"}
