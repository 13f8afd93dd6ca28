"""What the demcal Yade scripts share: Yade itself, the packing and its cache, the JCFpm sample, its bonds, the
input checks, the atomic output and the exit codes.

Imported by ``triaxial.py`` and ``brazilian.py`` (each puts its own folder on
``sys.path`` first) inside Debian's Python, never by the service.  A script
is ``main(sys.argv, load_input, run_test)``: INPUT.json to OUTPUT.json.

Exit codes: 0 success, 1 unexpected error, 2 bad input, 3 the simulation
produced NaN/inf or the sample exploded.  OUTPUT.json is written (atomically)
only on success.
"""

import fcntl
import glob
import hashlib
import json
import math
import os
import sys
import tempfile
import time
import traceback

# Yade's OpenMP loops sum forces in thread order: one thread keeps the results
# bit-for-bit reproducible.  Must be set before Yade (libgomp) is loaded.
os.environ.setdefault("OMP_NUM_THREADS", "1")

YADE_PY_DIR = "/usr/lib/x86_64-linux-gnu/yade-double/py"
sys.path.insert(0, YADE_PY_DIR)

import yade  # noqa: E402
from yade import pack, utils  # noqa: E402
from yade.wrapper import (  # noqa: E402
    Bo1_Box_Aabb,
    Bo1_Sphere_Aabb,
    ForceResetter,
    FrictMat,
    Ig2_Box_Sphere_ScGeom,
    Ig2_Sphere_Sphere_ScGeom,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Ip2_JCFpmMat_JCFpmMat_JCFpmPhys,
    JCFpmMat,
    JCFpmPhys,
    Law2_ScGeom_FrictPhys_CundallStrack,
    Law2_ScGeom_JCFpmPhys_JointedCohesiveFrictionalPM,
    NewtonIntegrator,
    TriaxialStressController,
)

O = yade.Omega()

# ---------------------------------------------------------------- constants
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

# Time step: fixed fraction of the P-wave estimate.  GlobalStiffnessTimeStepper
# ignores the zero-force bonds of a freshly bonded sample, overestimates dt
# about 4x and breaks most bonds within a few hundred steps.
DT_SAFETY = 0.5                  # O.dt = DT_SAFETY * PWaveTimeStep() [-]

# Stress and strain of the controller are refreshed every step, so that each
# record is current (it costs 6 force look-ups per step).
STRESS_STRAIN_INTERVAL = 1

PROGRESS_EVERY_ITERATIONS = 5000  # stdout progress line (and explosion check) period
MIN_CHECKPOINT_ITERATIONS = 100   # saving costs a few steps' time at any size: never more often

EXIT_ERROR, EXIT_BAD_INPUT, EXIT_SIMULATION_FAILED = 1, 2, 3

MICROPARAMETER_KEYS = ["young_modulus_pa", "stiffness_ratio", "tensile_strength_pa", "cohesion_pa",
                       "bond_friction_angle_deg", "residual_friction_angle_deg", "damping"]
SAMPLE_KEYS = ["width_m", "height_m", "mean_radius_m", "radius_fuzz", "density_kg_m3", "interaction_range",
               "packing_seed"]


class BadInput(Exception):
    """The input file is missing a key or holds an unusable value."""


class SimulationFailed(Exception):
    """The simulation produced NaN/inf or the sample exploded."""


# ------------------------------------------------------------------- input
def read_input(path, required_keys, top_level_keys, positive_keys=()):
    """The input document with every required key present and numeric: sections of finite numbers, the
    `positive_keys` above 0, a recording period of at least one step and an interaction range of at least 1."""
    try:
        with open(path) as f:
            cfg = json.load(f)
    except (OSError, ValueError) as exc:
        raise BadInput("cannot read %s: %s" % (path, exc)) from exc
    if not isinstance(cfg, dict):
        raise BadInput("the input must be a JSON object")
    for key in (*top_level_keys, *required_keys):
        if key not in cfg:
            raise BadInput("missing key: %s" % key)
    for section, keys in required_keys.items():
        if not isinstance(cfg[section], dict):
            raise BadInput("%s must be an object" % section)
        for key in keys:
            if key not in cfg[section]:
                raise BadInput("missing key: %s.%s" % (section, key))
            value = cfg[section][key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise BadInput("%s.%s must be a finite number" % (section, key))
    for section, key in positive_keys:
        if not cfg[section][key] > 0:
            raise BadInput("%s.%s must be > 0" % (section, key))
    if cfg["loading"]["record_every_iterations"] < 1:
        raise BadInput("loading.record_every_iterations must be >= 1")
    if cfg["sample"]["interaction_range"] < 1:
        raise BadInput("sample.interaction_range must be >= 1")
    return cfg


def write_json_atomically(path, data):
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=".json")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are read by other users
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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


# ----------------------------------------------------------------- packing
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
    """Return (list of ((x, y, z), r), cache_hit, seconds). A build is checkpointed (``Checkpoint``) beside its
    cache file, as ``packing-<key>.json.partial``, where every worker that reads the cache finds it.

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
    start = time.time()
    os.makedirs(cache_dir, exist_ok=True)
    # One process builds a missing packing while the others wait for it on
    # this lock, instead of all building the same one (minutes at large sizes).
    with open(path + ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if os.path.exists(path):
            spheres = read_cached_packing(path, geometry)
            if spheres is not None:
                return spheres, True, time.time() - start
        checkpoint = Checkpoint(path + ".partial", every_sphere_iterations)
        spheres = generate_packing(sample, checkpoint)
        write_json_atomically(path, {"geometry": geometry,
                                     "spheres": [list(c) + [r] for c, r in spheres]})
        checkpoint.clear()
    return spheres, False, checkpoint.earlier_wall_seconds + time.time() - start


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


# ------------------------------------------------------------------- model
def build_scene(cfg, spheres):
    """Materials, walls, spheres and engines.  Returns the engines we drive."""
    micro, sample = cfg["microparameters"], cfg["sample"]
    gamma = sample["interaction_range"]
    O.reset()

    sphere_mat = O.materials.append(JCFpmMat(
        young=micro["young_modulus_pa"], poisson=micro["stiffness_ratio"],
        tensileStrength=micro["tensile_strength_pa"], cohesion=micro["cohesion_pa"],
        frictionAngle=math.radians(micro["bond_friction_angle_deg"]),
        residualFrictionAngle=math.radians(micro["residual_friction_angle_deg"]),
        density=sample["density_kg_m3"]))
    # Frictionless platens.  Wall young = Em gives wall contacts the stiffness
    # of sphere-sphere contacts (kn ~ E r), so they do not need a smaller time
    # step than PWaveTimeStep() of the spheres (the thesis's 1e12 Pa walls
    # would be 20x stiffer than the sample's contacts).
    wall_mat = O.materials.append(FrictMat(
        young=micro["young_modulus_pa"], poisson=micro["stiffness_ratio"],
        frictionAngle=0.0, density=0.0))

    # Walls first, so that their body ids 0..5 are the controller's defaults
    # (left/right x, bottom/top y, back/front z).  They are put on the
    # spheres' bounding box: touching the packing's flat faces without the
    # tiny overlaps left from the packing walls, which Em would turn into
    # an initial platen stress.
    radii = [r for _, r in spheres]
    mn = [min(c[i] - r for c, r in spheres) for i in range(3)]
    mx = [max(c[i] + r for c, r in spheres) for i in range(3)]
    O.bodies.append(utils.aabbWalls([mn, mx], thickness=0, material=wall_mat))
    for c, r in spheres:
        O.bodies.append(utils.sphere(c, r, material=sphere_mat))

    sphere_aabb = Bo1_Sphere_Aabb(aabbEnlargeFactor=gamma)
    sphere_geom = Ig2_Sphere_Sphere_ScGeom(interactionDetectionFactor=gamma)
    # Bonds form for every contact created while O.iter < cohesiveTresholdIteration,
    # i.e. in the first (bonding) step only.  JCFpm takes each fresh contact's
    # current distance as its equilibrium one (JCFpmPhys.initD), so the bonds
    # start stress-free whatever the overlaps of the packing.
    triax = TriaxialStressController(
        thickness=0, internalCompaction=False, stressMask=0b111,
        computeStressStrainInterval=STRESS_STRAIN_INTERVAL)
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([sphere_aabb, Bo1_Box_Aabb()]),
        InteractionLoop(
            [sphere_geom, Ig2_Box_Sphere_ScGeom()],
            [Ip2_FrictMat_FrictMat_FrictPhys(),
             Ip2_JCFpmMat_JCFpmMat_JCFpmPhys(cohesiveTresholdIteration=1)],
            [Law2_ScGeom_JCFpmPhys_JointedCohesiveFrictionalPM(),
             Law2_ScGeom_FrictPhys_CundallStrack()]),
        triax,
        NewtonIntegrator(damping=micro["damping"], gravity=(0, 0, 0)),
    ]
    O.dt = DT_SAFETY * utils.PWaveTimeStep()
    return triax, sphere_aabb, sphere_geom, max(radii)


def bond(sphere_aabb, sphere_geom, n_spheres):
    """One step with the enlarged interaction range creates the bonds, then detection goes back to contact
    range. Returns how many bonds were created."""
    advance(1)
    sphere_aabb.aabbEnlargeFactor = 1.0
    sphere_geom.interactionDetectionFactor = 1.0
    bonds_created = count_bonds()
    progress("bonds created: %d (bonded coordination %.2f)"
             % (bonds_created, 2.0 * bonds_created / n_spheres))
    return bonds_created


def count_bonds():
    return sum(1 for i in O.interactions
               if i.isReal and isinstance(i.phys, JCFpmPhys) and i.phys.isCohesive)


def advance(iterations):
    """Run the simulation for some steps, synchronously.

    O.step() rather than O.run(n, True): the latter waits for the simulation
    thread by polling and costs ~40 ms of wall time per call (measured: 20
    steps of a 478-sphere sample take 40 ms with O.run, 15 ms with O.step).
    """
    for _ in range(iterations):
        O.step()


def progress(msg):
    print(msg, flush=True)


# -------------------------------------------------------------------- main
def main(argv, load, run):
    """INPUT.json to OUTPUT.json through a script's `load` and `run`, with the exit codes of the module
    docstring."""
    if len(argv) != 3:
        print("usage: %s INPUT.json OUTPUT.json" % argv[0], file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        cfg = load(argv[1])
    except BadInput as exc:
        print("bad input: %s" % exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        write_json_atomically(argv[2], run(cfg))
    except BadInput as exc:  # found only once the packing is at hand
        print("bad input: %s" % exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    except SimulationFailed as exc:
        print("simulation failed: %s" % exc, file=sys.stderr)
        return EXIT_SIMULATION_FAILED
    except Exception as exc:  # any other failure: report it, no output file
        traceback.print_exc()
        print("error: %s: %s" % (type(exc).__name__, exc), file=sys.stderr)
        return EXIT_ERROR
    return 0
