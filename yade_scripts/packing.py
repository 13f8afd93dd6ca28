"""The dense packing of a box and its cache: built once per geometry and seed, read back by every run.

Imported by ``triaxial.py`` and ``brazilian.py`` inside Debian's Python (after ``common``, which loads Yade).
"""

import fcntl
import hashlib
import json
import math
import os
import sys
import time

from checkpoint import Checkpoint, engine
from common import (
    DT_SAFETY,
    PROGRESS_EVERY_ITERATIONS,
    O,
    SimulationFailed,
    advance,
    progress,
    write_json_atomically,
    yade,
)
from yade import pack, utils
from yade.wrapper import (
    Bo1_Box_Aabb,
    Bo1_Sphere_Aabb,
    ForceResetter,
    FrictMat,
    Ig2_Box_Sphere_ScGeom,
    Ig2_Sphere_Sphere_ScGeom,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Law2_ScGeom_FrictPhys_CundallStrack,
    NewtonIntegrator,
    TriaxialStressController,
)

# Packing: a loose random cloud in the requested box, compacted against six
# fixed walls by growing the (cohesionless, nearly frictionless) spheres, as
# randomDensePack's aperiodic TriaxialTest does.  Packing against walls gives
# flat faces: a packing cropped from a periodic randomDensePack has a rough,
# half-empty boundary layer, the platens then touch one sphere per face and
# crush the bonded sample (all bonds lost at 10 MPa, measured).
# Growth happens before bonding, so bond stiffness and cross-section are
# those of the final radii.  Generic stiff-enough material: at
# PACKING_STRESS_PA / PACKING_YOUNG_PA = 1e-4 the overlaps are negligible.
PACKING_SOLID_FRACTION = 0.57    # reached in a walled box (wall effect); sets the sphere count [-]
CLOUD_RADIUS_SCALE = 0.75        # initial radii / final radii: a cloud of solid fraction ~0.24 [-]
PACKING_FRICTION_DEG = 1.0       # compaction friction (as randomDensePack's TriaxialTest) [deg]
PACKING_YOUNG_PA = 1e9
PACKING_DENSITY_KG_M3 = 2700.0
PACKING_STRESS_PA = 1e5          # isotropic stress at which the growth stops [Pa]
PACKING_GROWTH_FAST, PACKING_GROWTH_SLOW = 1.002, 1.0002  # radius multipliers per control step [-]
PACKING_UNBALANCED = 0.01
PACKING_STRESS_TOLERANCE = 0.01
PACKING_CHUNK_ITERATIONS = 200
MAX_PACKING_ITERATIONS = 2000000
# Bump when the packing recipe changes, so old cache files are not reused.
PACKING_RECIPE = "walled-growth-v1-yade-" + yade.config.version


def generate_packing(sample, checkpoint):
    """Dense packing of the box (0,0,0)-(w,h,w): list of ((x, y, z), r), going on from `checkpoint`'s last save
    where it has one.

    Deterministic for a given seed with one OpenMP thread (makeCloud is
    seeded; the dynamics is then sequential).
    """
    if checkpoint.load() is None:
        checkpoint.start(build_packing_scene(sample))
    grower = engine(TriaxialStressController)
    while True:
        advance(PACKING_CHUNK_ITERATIONS)
        unbalanced = utils.unbalancedForce()
        if math.isfinite(unbalanced) and unbalanced < PACKING_UNBALANCED and \
                abs(grower.meanStress + PACKING_STRESS_PA) / PACKING_STRESS_PA < PACKING_STRESS_TOLERANCE:
            break
        if O.iter > MAX_PACKING_ITERATIONS:
            raise SimulationFailed("packing did not settle in %d iterations" % MAX_PACKING_ITERATIONS)
        if O.iter % PROGRESS_EVERY_ITERATIONS < PACKING_CHUNK_ITERATIONS:
            progress("packing it %d: unbalanced %.4g, mean stress %.4g kPa (goal %.4g)"
                     % (O.iter, unbalanced, -grower.meanStress / 1e3, PACKING_STRESS_PA / 1e3))
        if checkpoint.save_if_due(dict):
            grower = engine(TriaxialStressController)
    spheres = [(tuple(float(v) for v in b.state.pos), float(b.shape.radius))
               for b in O.bodies if b.dynamic]
    O.reset()
    return spheres


def build_packing_scene(sample):
    """The loose cloud in the box's six walls and the engines that grow it; returns the number of spheres."""
    width, height = sample["width_m"], sample["height_m"]
    r, fuzz = sample["mean_radius_m"], sample["radius_fuzz"]
    r_min, r_max = r * (1 - fuzz), r * (1 + fuzz)
    # mean of r^3 for r uniform in [r_min, r_max]
    mean_r3 = (r_max ** 4 - r_min ** 4) / (4 * (r_max - r_min)) if fuzz > 0 else r ** 3
    n_spheres = int(round(PACKING_SOLID_FRACTION * width ** 2 * height
                          / (4.0 / 3.0 * math.pi * mean_r3)))

    O.reset()
    mat = O.materials.append(FrictMat(
        young=PACKING_YOUNG_PA, poisson=0.5, frictionAngle=math.radians(PACKING_FRICTION_DEG),
        density=PACKING_DENSITY_KG_M3))
    O.bodies.append(utils.aabbWalls([(0, 0, 0), (width, height, width)], thickness=0, material=mat))
    cloud = pack.SpherePack()
    cloud.makeCloud((0, 0, 0), (width, height, width), r * CLOUD_RADIUS_SCALE, fuzz,
                    n_spheres, False, seed=int(sample["packing_seed"]))
    cloud.toSimulation(material=mat)
    grower = TriaxialStressController(
        thickness=0, internalCompaction=True, stressMask=0b111,
        goal1=-PACKING_STRESS_PA, goal2=-PACKING_STRESS_PA, goal3=-PACKING_STRESS_PA,
        maxMultiplier=PACKING_GROWTH_FAST, finalMaxMultiplier=PACKING_GROWTH_SLOW)
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()]),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom(), Ig2_Box_Sphere_ScGeom()],
                        [Ip2_FrictMat_FrictMat_FrictPhys()],
                        [Law2_ScGeom_FrictPhys_CundallStrack()]),
        grower,
        NewtonIntegrator(damping=0.4, gravity=(0, 0, 0)),
    ]
    O.dt = DT_SAFETY * utils.PWaveTimeStep()
    return n_spheres


def get_packing(sample, cache_dir, every_sphere_iterations=0.0):
    """Return (list of ((x, y, z), r), cache_hit, seconds, cpu_seconds): the wall time of the read or the build,
    and the CPU of this process's build (0 on a hit), its checkpointed attempts included. A build is checkpointed
    (``Checkpoint``) beside its cache file, as ``packing-<key>.json.partial``, where every worker that reads the
    cache finds it.

    The cache is JSON, not SpherePack.save(): save() writes 6 significant
    digits, so a reloaded packing would differ from a freshly generated one
    and the first run would not match the later ones.  Python's float repr
    round-trips exactly.
    """
    geometry = {k: sample[k] for k in ("width_m", "height_m", "mean_radius_m",
                                       "radius_fuzz", "packing_seed")}
    geometry["recipe"] = PACKING_RECIPE
    key = hashlib.sha256(json.dumps(geometry, sort_keys=True).encode()).hexdigest()[:20]
    path = os.path.join(cache_dir, "packing-%s.json" % key)
    start, cpu_start = time.time(), time.process_time()
    os.makedirs(cache_dir, exist_ok=True)
    # One process builds a missing packing while the others wait for it on
    # this lock, instead of all building the same one (minutes at large sizes).
    with open(path + ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if os.path.exists(path):
            spheres = read_cached_packing(path, geometry)
            if spheres is not None:
                return spheres, True, time.time() - start, 0.0
        checkpoint = Checkpoint(path + ".partial", every_sphere_iterations)
        spheres = generate_packing(sample, checkpoint)
        write_json_atomically(path, {"geometry": geometry,
                                     "spheres": [list(c) + [r] for c, r in spheres]})
        checkpoint.clear()
    return (spheres, False, checkpoint.earlier_wall_seconds + time.time() - start,
            checkpoint.earlier_cpu_seconds + time.process_time() - cpu_start)


def read_cached_packing(path, geometry):
    """The cached spheres, or None (said on stderr) where the file is not a
    packing of this geometry: a truncated write, a disk error or a hand edit
    is built again instead of failing every simulation that meets it."""
    try:
        with open(path) as f:
            cached = json.load(f)
        if cached["geometry"] != geometry:
            raise ValueError("it holds another geometry")
        return [(tuple(float(v) for v in s[:3]), float(s[3])) for s in cached["spheres"]]
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        print("packing cache %s unreadable (%s): building it again" % (path, exc), file=sys.stderr, flush=True)
        return None
