"""Checkpoints of a long Yade run: its scene and the script's own state, saved as it goes and loaded back.

Imported by ``packing.py`` and ``triaxial.py`` inside Debian's Python (after ``common``, which loads Yade).
"""

import fcntl
import glob
import json
import math
import os
import sys
import time

from common import BadInput, O, progress, write_json_atomically

MIN_CHECKPOINT_ITERATIONS = 100   # saving costs a few steps' time at any size: never more often


def checkpoint_settings(cfg):
    """(path, every_sphere_iterations) of the input's optional ``checkpoint`` object, or (None, 0) without one."""
    checkpoint = cfg.get("checkpoint")
    if checkpoint is None:
        return None, 0.0
    every = checkpoint.get("every_sphere_iterations") if isinstance(checkpoint, dict) else None
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("path"), str) \
            or isinstance(every, bool) or not isinstance(every, (int, float)) or not math.isfinite(every):
        raise BadInput("checkpoint must be an object with a string path and a finite every_sphere_iterations")
    return checkpoint["path"], float(every)


# ------------------------------------------------------------- checkpoints
class Checkpoint:
    """A long run's scene (``O.save``) and the script's own state (JSON), saved every so many iterations, so that
    a run killed after hours (a worker's kill -9, a lost machine) goes on from its last save, bit for bit.

    The period is `every_sphere_iterations` / spheres (about the same wall time at every size: a step costs about
    3 µs per sphere on one core), at least ``MIN_CHECKPOINT_ITERATIONS``; `path` None or a period <= 0 saves
    nothing. Two files per save: ``<path>.scene-<n>.bin.gz`` and ``<path>.json``, the state, written last and
    naming its scene, so that a kill between the two leaves the previous pair whole.

    Two runs of the same input at once (two calibrations that ask for the same point) would write the same files:
    the first to save or to find a save holds ``<path>.lock`` until it exits, and the other waits for it there,
    then goes on from what it finds (nothing, once the first has succeeded): the same run either way.

    Every save is followed by loading the scene just saved. A loaded scene does not go on exactly as the saved one
    would have (Yade does not save the collider's timing nor the wall servo's last translation: measured, the
    walls move 3e-8 m apart in the first step); loading it in the uninterrupted run too makes the run that was
    killed and the one that was not the same run.
    """

    def __init__(self, path, every_sphere_iterations):
        self.path, self.every_sphere_iterations = path, every_sphere_iterations
        self.every_iterations = None  # set by start() or load()
        self.saves = 0
        self.saved_at_iteration = 0
        self.resumed_at_iteration = None
        self.started_at = time.time()
        self._lock = None
        # The attempts' before this one, as far as their last save (what they did after it is done again).
        self.earlier_wall_seconds = self.earlier_cpu_seconds = 0.0

    def wall_seconds(self):
        """Of the run, its earlier attempts included."""
        return self.earlier_wall_seconds + time.time() - self.started_at

    def cpu_seconds(self):
        """This process's, and the earlier attempts'."""
        return self.earlier_cpu_seconds + time.process_time()

    @property
    def enabled(self):
        return self.path is not None and self.every_sphere_iterations > 0

    def start(self, spheres):
        """The run is fresh, with this many spheres: its period follows from them."""
        self.every_iterations = max(MIN_CHECKPOINT_ITERATIONS, int(round(self.every_sphere_iterations / spheres))) \
            if self.enabled else None

    def load(self):
        """The state saved last, with its scene loaded into O; None where there is none. An unreadable one is said
        on stderr and cleared: the run starts again rather than failing on it."""
        if not self.enabled or not os.path.exists(self.path + ".json"):
            return None
        self.hold()
        if not os.path.exists(self.path + ".json"):  # the run that held it has finished
            return None
        try:
            with open(self.path + ".json") as f:
                saved = json.load(f)
            O.load(os.path.join(os.path.dirname(self.path), saved["scene"]))
            self.saves, self.every_iterations = saved["saves"], saved["every_iterations"]
            self.earlier_wall_seconds, self.earlier_cpu_seconds = saved["wall_seconds"], saved["cpu_seconds"]
        except Exception as exc:  # a truncated or foreign file: Yade raises RuntimeError, JSON ValueError
            print("checkpoint %s unreadable (%s): starting again" % (self.path, exc), file=sys.stderr, flush=True)
            self.clear()
            return None
        self.saved_at_iteration = self.resumed_at_iteration = O.iter
        progress("checkpoint %d loaded: resuming at iteration %d" % (self.saves, O.iter))
        return saved["state"]

    def save_if_due(self, state_of):
        """Save ``state_of()`` with the scene once the period has passed since the last save (or the start), and
        load it back. True when it did: the Python handles of the scene's engines are then stale (``engine``)."""
        if self.every_iterations is None or O.iter - self.saved_at_iteration < self.every_iterations:
            return False
        self.hold()
        self.saves += 1
        directory, name = os.path.split(self.path)
        scene = "%s.scene-%d.bin.gz" % (name, self.saves)
        tmp = os.path.join(directory, ".tmp-" + scene)  # O.save picks the format from the name's ending
        O.save(tmp)
        os.replace(tmp, os.path.join(directory, scene))
        write_json_atomically(self.path + ".json", {"scene": scene, "saves": self.saves,
                                                    "every_iterations": self.every_iterations,
                                                    "wall_seconds": self.wall_seconds(),
                                                    "cpu_seconds": self.cpu_seconds(), "state": state_of()})
        for old in glob.glob(glob.escape(self.path) + ".scene-*.bin.gz"):
            if os.path.basename(old) != scene:
                os.unlink(old)
        O.load(os.path.join(directory, scene))
        self.saved_at_iteration = O.iter
        progress("checkpoint %d saved at iteration %d" % (self.saves, O.iter))
        return True

    def hold(self):
        """Hold the run's lock until the process exits (waiting for another run of the same input to end)."""
        if self._lock is None:
            self._lock = open(self.path + ".lock", "a")
            fcntl.flock(self._lock, fcntl.LOCK_EX)

    def clear(self):
        """Remove the saves; the lock file stays, since another run may be waiting on it."""
        if self.path is not None:
            prefix = glob.escape(self.path)
            for old in glob.glob(prefix + ".scene-*.bin.gz") + glob.glob(prefix + ".json"):
                os.unlink(old)

    def diagnostics(self):
        return {"checkpoint_every_iterations": self.every_iterations, "checkpoint_saves": self.saves,
                "resumed_at_iteration": self.resumed_at_iteration}


def engine(kind):
    """The scene's engine of this type (after ``O.load`` the Python handles of the old scene are stale)."""
    return next(e for e in O.engines if isinstance(e, kind))
