"""`demcal-worker` / `python -m demcal.worker`: claim queued calibrations and run them.

SIGTERM or SIGINT: stop taking work, abandon the evaluation in flight (its
Yade runs are killed, nothing of it is stored), give the calibration's lease
back so another worker resumes it at once, exit 0.

A database that does not answer (down, restarting) does not end the worker:
it asks again every DATABASE_RETRY_S, keeps an evaluation's store trying for
up to two minutes (only under its lease), and gives back a job it cannot go on
with, to be resumed by replay.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading

from demcal.calibration import SimulatorUnavailable
from demcal.settings import get_settings
from demcal.storage.database import (
    DATABASE_UNAVAILABLE,
    SchemaOutdated,
    check_schema,
    create_session_factory,
    engine_from_settings,
)
from demcal.storage.queue import claim_next
from demcal.worker.executors import open_executors
from demcal.worker.runner import WorkerShutdown, run_job

log = logging.getLogger("demcal.worker")
DATABASE_RETRY_S = 2.0
"""How long an idle worker waits before it asks a database that did not answer again."""


def stopping_on_signal(shutdown: WorkerShutdown):
    """A signal handler that sets `shutdown` (which kills the running job's simulations too) from a thread of its
    own. Set in the handler itself, it could deadlock: the handler runs in the main thread, which may be inside
    `shutdown.wait()` holding the Event's lock (between its timeout and its return), and `set()` takes that lock.
    Seen as a worker that logged "SIGTERM: stopping" and never exited."""

    def on_signal(signum, _frame) -> None:
        log.info("%s: stopping", signal.Signals(signum).name)
        threading.Thread(target=shutdown.set, name="shutdown", daemon=True).start()

    return on_signal


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="demcal-worker", description=__doc__)
    parser.add_argument("--once", action="store_true", help="exit when the queue is empty")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = get_settings()
    engine = engine_from_settings(settings)
    try:
        check_schema(engine)
    except SchemaOutdated as error:
        sys.exit(f"demcal-worker: {error}")
    sessions = create_session_factory(engine)
    worker_id = f"{socket.gethostname()}:{os.getpid()}"
    shutdown = WorkerShutdown()
    try:
        executors = open_executors(settings)
    except (ValueError, SimulatorUnavailable) as error:
        sys.exit(f"demcal-worker: {error}")
    log.info("executor: %s", executors.description)

    on_signal = stopping_on_signal(shutdown)
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log.info("worker %s on %s", worker_id, engine.url.render_as_string(hide_password=True))
    while not shutdown.is_set():
        try:
            calibration_id = claim_next(sessions, worker_id, settings.lease_s)
            if calibration_id is None:
                if args.once:
                    break
                shutdown.wait(settings.poll_interval_s)
                continue
            log.info("claimed calibration %s", calibration_id)
            run_job(sessions, calibration_id, worker_id, executors.make_simulator, settings.lease_s, shutdown)
        except DATABASE_UNAVAILABLE as error:
            # Down or restarting: wait and ask again. A job whose end could not be written is resumed by replay
            # once its lease runs out.
            pause_s = max(settings.poll_interval_s, DATABASE_RETRY_S)
            log.warning("the database is unavailable (%s); asking again in %.0f s", type(error).__name__, pause_s)
            shutdown.wait(pause_s)
    engine.dispose()
    executors.close()


if __name__ == "__main__":
    main()
