"""``lola campaign --cluster ADDRESS``: the same scenes on a running Dask distributed scheduler.

For campaigns that outgrow one machine. Each scene is one task (``run.compute_scene``); its
record comes back to this process, which writes the failed scenes' files and recordings into
``--out`` (``run.store``), so the workers need no shared file system, only this project
installed at the same version (and its ``deploy`` package importable). Run the workers with one
thread each (``dask worker ADDRESS --nthreads 1``): a scene is a single-threaded Python loop, and
threads of one worker would share its interpreter lock. Dask's nanny starts workers with
single-threaded BLAS (its ``pre-spawn-environ``), as the local pool does. Needs the optional
extra ``cluster`` (``distributed``).
"""

from __future__ import annotations

import importlib.util
import uuid
from collections.abc import Callable, Iterable
from typing import Any

from deploy import extras
from deploy.campaign.run import SceneTask, compute_scene, error_record, store

MISSING = extras.text("distributed", "--cluster")


def available() -> bool:
    return importlib.util.find_spec("distributed") is not None


def run_tasks_on(
    address: str,
    tasks: Iterable[SceneTask],
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[list[dict[str, Any]], int]:
    """(the records in task order, the scheduler's worker threads at the start)."""
    from distributed import Client, as_completed

    tasks = list(tasks)
    run_id = uuid.uuid4().hex[:8]
    results: dict[int, dict[str, Any]] = {}
    with Client(address, set_as_default=False) as client:
        threads = sum(client.nthreads().values())
        futures = [
            client.submit(compute_scene, t, key=f"lola-campaign-{run_id}-{t.index}", pure=False)
            for t in tasks
        ]
        owner = {f.key: t for f, t in zip(futures, tasks)}
        try:
            for fut in as_completed(futures, loop=client.loop):
                task = owner[fut.key]
                try:
                    rec = store(fut.result(), task.out)
                except Exception as exc:  # the task was lost or its worker died
                    rec = error_record(task, f"cluster task failed: {type(exc).__name__}: {exc}")
                results[task.index] = rec
                if on_result is not None:
                    on_result(rec)
        except BaseException:
            client.cancel(futures)
            raise
    return [results[t.index] for t in tasks], threads
