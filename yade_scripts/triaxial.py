"""Triaxial compression test of a bonded-particle rock sample (Yade, JCFpm).

Usage (never through the ``yade`` launcher, which opens network ports)::

    OMP_NUM_THREADS=1 /usr/bin/python3 yade_scripts/triaxial.py INPUT.json OUTPUT.json

Protocol (thesis section 3.2 / appendix B, corrected so that bonds survive):

1. dense packing of the box: a seeded random cloud compacted against six
   walls by particle growth, before any bond exists (cached on disk);
2. one step with interaction range gamma creates the (stress-free) JCFpm
   bonds, then the detection factors go back to 1 -- the dense packing *is*
   the compaction, particles are never grown after bonding;
3. isotropic confinement to sigma3 by stress-controlled walls;
4. axial (y) strain-controlled loading, lateral (x, z) walls held at sigma3,
   recorded every ``record_every_iterations`` steps until the post-peak drop,
   the strain limit or the iteration limit; each point is streamed on stdout
   as it is recorded (``STREAM_PREFIX``).

Sign convention inside Yade: tension positive.  Everything written to
OUTPUT.json is compression positive (strains and stresses); volumetric strain
is positive for compaction, negative for dilation.

Exit codes: 0 success, 1 unexpected error, 2 bad input, 3 the simulation
produced NaN/inf or the sample exploded.  OUTPUT.json is written (atomically)
only on success.
"""

import fcntl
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

# Isotropic confinement (thesis stability rule).
STABILITY_TOLERANCE = 1e-3       # on unbalancedForce and on relative mean stress error [-]
CONFINEMENT_CHUNK_ITERATIONS = 100
MAX_CONFINEMENT_ITERATIONS = 200000

# Stress and strain of the controller are refreshed every step, so that each
# record is current (it costs 6 force look-ups per step).
STRESS_STRAIN_INTERVAL = 1

# Stop rule (thesis): no post-peak stop before this many loading iterations;
# stop when sigma_d falls below this fraction of its peak so far.
MIN_LOADING_ITERATIONS_BEFORE_STOP = 1000
POST_PEAK_RATIO = 0.9
POST_PEAK_RATIO_LOW_CONFINEMENT = 0.5
LOW_CONFINEMENT_PA = 0.5e6       # sigma3 <= this uses the low-confinement ratio

# A sphere whose centre leaves the walls' box by more than this many maximum
# radii means the sample exploded.
ESCAPE_DISTANCE_IN_RADII = 2.0
# Unconfined compression: the side walls are moved this many maximum radii
# away from the sample, out of reach of its lateral expansion.
SIDE_WALL_PARKING_IN_RADII = 20.0
PROGRESS_EVERY_ITERATIONS = 5000  # stdout progress line (and explosion check) period
# Every recorded point is also printed on stdout, as it is recorded, on a line of
# its own: this prefix, then the JSON list [axial strain, sigma_d MPa, volumetric
# strain, lateral strain] (compression positive). The worker reads the stream to
# stop an evaluation early (worker/simulator.py reads the same prefix).
STREAM_PREFIX = "demcal-point "

# TriaxialStressController.stress(i) takes the controller's boundary number,
# not a body id; measured: 0, 1 are the x walls, 2, 3 the y walls, 4, 5 the z walls
# (with the walls as bodies 0..5, as here, both readings coincide).
STRESS_INDEX = {"x": (0, 1), "y": (2, 3), "z": (4, 5)}
AXIS_COMPONENT = {"x": 0, "y": 1, "z": 2}

EXIT_ERROR, EXIT_BAD_INPUT, EXIT_SIMULATION_FAILED = 1, 2, 3

REQUIRED_KEYS = {
    "microparameters": ["young_modulus_pa", "stiffness_ratio", "tensile_strength_pa",
                        "cohesion_pa", "bond_friction_angle_deg",
                        "residual_friction_angle_deg", "damping"],
    "sample": ["width_m", "height_m", "mean_radius_m", "radius_fuzz", "density_kg_m3",
               "interaction_range", "packing_seed"],
    "loading": ["platen_velocity_m_s", "max_axial_strain", "record_every_iterations",
                "max_iterations"],
}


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


def load_input(path):
    cfg = read_input(path, REQUIRED_KEYS, ("confining_pressure_pa", "packing_cache_dir"))
    if not cfg["confining_pressure_pa"] >= 0:
        raise BadInput("confining_pressure_pa must be >= 0 (0 is unconfined compression)")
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


# ----------------------------------------------------------------- packing
def generate_packing(sample):
    """Dense packing of the box (0,0,0)-(w,h,w): list of ((x, y, z), r).

    Deterministic for a given seed with one OpenMP thread (makeCloud is
    seeded; the dynamics is then sequential).
    """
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
    while True:
        advance(PACKING_CHUNK_ITERATIONS)
        unbalanced = utils.unbalancedForce()
        if math.isfinite(unbalanced) and unbalanced < PACKING_UNBALANCED and \
                abs(grower.meanStress + PACKING_STRESS_PA) / PACKING_STRESS_PA < PACKING_STRESS_TOLERANCE:
            break
        if O.iter > MAX_PACKING_ITERATIONS:
            raise SimulationFailed("packing did not settle in %d iterations" % MAX_PACKING_ITERATIONS)
    spheres = [(tuple(float(v) for v in b.state.pos), float(b.shape.radius))
               for b in O.bodies if b.dynamic]
    O.reset()
    return spheres


def get_packing(sample, cache_dir):
    """Return (list of ((x, y, z), r), cache_hit, seconds).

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
        spheres = generate_packing(sample)
        write_json_atomically(path, {"geometry": geometry,
                                     "spheres": [list(c) + [r] for c, r in spheres]})
    return spheres, False, time.time() - start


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


def axis_stress(triax, axis):
    """Mean compressive (positive) normal stress of the two walls of an axis [Pa]."""
    a, b = STRESS_INDEX[axis]
    k = AXIS_COMPONENT[axis]
    return -(triax.stress(a)[k] + triax.stress(b)[k]) / 2.0


def free_the_sides(triax, r_max):
    """Unconfined compression: move the four side walls away and return a gauge of the lateral strains.

    Side walls held at zero stress by the controller run away from the sample
    (measured: an apparent dilation of 1 % at 0.05 % axial strain), so they
    are parked out of reach and the lateral strains are read, as a lab's
    gauges do, from the spheres on the side faces: (e_x, e_z), compression
    positive, from the mean displacement of each face's spheres.
    """
    triax.stressMask = 0b000
    triax.goal1 = triax.goal3 = 0.0  # strain-controlled at zero rate: the parked walls stay put
    spheres = [b for b in O.bodies if b.dynamic]
    faces = {}
    for axis in "xz":
        k = AXIS_COMPONENT[axis]
        low = min(b.state.pos[k] - b.shape.radius for b in spheres)
        high = max(b.state.pos[k] + b.shape.radius for b in spheres)
        faces[axis] = ([b for b in spheres if b.state.pos[k] - b.shape.radius < low + r_max],
                       [b for b in spheres if b.state.pos[k] + b.shape.radius > high - r_max], high - low)
    park = SIDE_WALL_PARKING_IN_RADII * r_max
    for wall_id, k, away in ((triax.wall_left_id, 0, -park), (triax.wall_right_id, 0, park),
                             (triax.wall_back_id, 2, -park), (triax.wall_front_id, 2, park)):
        position = O.bodies[wall_id].state.pos  # a copy: assign it back
        position[k] += away
        O.bodies[wall_id].state.pos = position
    start = {b.id: [b.state.pos[k] for k in range(3)] for b in spheres}

    def face_mean(bodies, k):
        return sum(b.state.pos[k] - start[b.id][k] for b in bodies) / len(bodies)

    def measure():
        return tuple(-(face_mean(high, AXIS_COMPONENT[axis]) - face_mean(low, AXIS_COMPONENT[axis])) / size
                     for axis, (low, high, size) in ((a, faces[a]) for a in "xz"))
    return measure


def platen_force(triax):
    """Mean compressive force of the two y platens [N]."""
    return (O.forces.f(triax.wall_top_id)[1] - O.forces.f(triax.wall_bottom_id)[1]) / 2.0


def check_sample_intact(triax, r_max):
    """Raise SimulationFailed on non-finite state or spheres flying out of the box."""
    values = [triax.width, triax.height, triax.depth] + [axis_stress(triax, a) for a in "xyz"]
    if not all(math.isfinite(v) for v in values):
        raise SimulationFailed("non-finite wall position or stress: %r" % values)
    lo = [O.bodies[triax.wall_left_id].state.pos[0], O.bodies[triax.wall_bottom_id].state.pos[1],
          O.bodies[triax.wall_back_id].state.pos[2]]
    hi = [O.bodies[triax.wall_right_id].state.pos[0], O.bodies[triax.wall_top_id].state.pos[1],
          O.bodies[triax.wall_front_id].state.pos[2]]
    margin = ESCAPE_DISTANCE_IN_RADII * r_max
    for b in O.bodies:
        if b.dynamic:  # spheres (walls are not dynamic)
            p = b.state.pos
            if not all(math.isfinite(p[i]) and lo[i] - margin < p[i] < hi[i] + margin
                       for i in range(3)):
                raise SimulationFailed("sample exploded: sphere %d at %s is outside the walls"
                                       % (b.id, tuple(p)))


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


# -------------------------------------------------------------- simulation
def run_test(cfg):
    t_start = time.time()
    sigma3 = float(cfg["confining_pressure_pa"])
    sample, loading = cfg["sample"], cfg["loading"]

    spheres, cache_hit, packing_seconds = get_packing(sample, cfg["packing_cache_dir"])
    triax, sphere_aabb, sphere_geom, r_max = build_scene(cfg, spheres)
    n_spheres = len(spheres)
    progress("packing: %d spheres, mean radius %.4g m, cache %s, %.1f s; dt = %.3e s"
             % (n_spheres, sum(r for _, r in spheres) / n_spheres,
                "hit" if cache_hit else "miss", packing_seconds, O.dt))

    bonds_created = bond(sphere_aabb, sphere_geom, n_spheres)

    # --- isotropic confinement by the six walls.  An unconfined (UCS) test has
    # nothing to confine: the bonds are stress-free and the sample at rest.
    triax.stressMask = 0b111
    triax.goal1 = triax.goal2 = triax.goal3 = -sigma3
    iter0 = O.iter
    converged = sigma3 == 0.0
    while not converged and O.iter - iter0 < MAX_CONFINEMENT_ITERATIONS:
        advance(CONFINEMENT_CHUNK_ITERATIONS)
        unbalanced = utils.unbalancedForce()  # NaN while every force is zero
        stress_error = abs(triax.meanStress + sigma3) / sigma3
        if (O.iter - iter0) % PROGRESS_EVERY_ITERATIONS == 0:
            check_sample_intact(triax, r_max)
            progress("confinement it %d: unbalanced %.4g, mean stress %.4f MPa"
                     % (O.iter - iter0, unbalanced, -triax.meanStress / 1e6))
        converged = math.isfinite(unbalanced) and unbalanced < STABILITY_TOLERANCE \
            and stress_error < STABILITY_TOLERANCE
    confinement_iterations = O.iter - iter0
    check_sample_intact(triax, r_max)
    bonds_at_loading_start = count_bonds()
    progress("confinement %s after %d iterations: sigma_x %.4f, sigma_y %.4f, sigma_z %.4f MPa;"
             " bonds %d (%.1f %% of created)"
             % ("converged" if converged else "NOT converged", confinement_iterations,
                axis_stress(triax, "x") / 1e6, axis_stress(triax, "y") / 1e6,
                axis_stress(triax, "z") / 1e6, bonds_at_loading_start,
                100.0 * bonds_at_loading_start / max(bonds_created, 1)))

    # --- axial loading: y strain-controlled, x and z held at sigma3 (at zero
    # stress in a UCS test: they follow the sample's lateral expansion without
    # pushing on it, and so still measure its lateral strain).
    # The controller's strain-controlled goal is a strain *rate*: each y wall
    # moves at 0.5*goal2*height, so the platens close at goal2*height.  With
    # goal2 = -v/H0 the sample shortens at v (thesis: rate = v/H).
    h0, w0, d0 = triax.height, triax.width, triax.depth
    strain_rate = loading["platen_velocity_m_s"] / h0
    if sigma3 == 0.0:
        measure_sides = free_the_sides(triax, r_max)
    else:
        triax.stressMask = 0b101
        triax.goal1 = triax.goal3 = -sigma3
    triax.goal2 = -strain_rate

    record_every = int(loading["record_every_iterations"])
    max_iterations = int(loading["max_iterations"])  # loading phase only
    max_strain = float(loading["max_axial_strain"])
    drop_ratio = POST_PEAK_RATIO_LOW_CONFINEMENT if sigma3 <= LOW_CONFINEMENT_PA else POST_PEAK_RATIO
    curves = {"axial_strain": [], "deviatoric_stress_mpa": [], "volumetric_strain": [],
              "lateral_strain": []}

    def record():
        e_a = (h0 - triax.height) / h0
        if sigma3 == 0.0:
            e_x, e_z = measure_sides()
            sigma_d = platen_force(triax) / (w0 * d0) / 1e6
        else:
            e_x = (w0 - triax.width) / w0
            e_z = (d0 - triax.depth) / d0
            sigma_d = (axis_stress(triax, "y") - sigma3) / 1e6
        point = (e_a, sigma_d, e_a + e_x + e_z, (e_x + e_z) / 2.0)
        if not all(math.isfinite(v) for v in point):
            raise SimulationFailed("non-finite record at loading iteration %d: %r"
                                   % (O.iter - iter_load0, point))
        for name, v in zip(curves, point, strict=True):
            curves[name].append(v)
        print(STREAM_PREFIX + json.dumps(point), flush=True)
        return e_a, sigma_d

    iter_load0 = O.iter
    record()  # strain 0 (sigma_d ~ 0 after the isotropic phase)
    peak, strain_at_peak = -math.inf, 0.0
    stop_reason = None
    while stop_reason is None:
        advance(record_every)
        loading_iterations = O.iter - iter_load0
        e_a, sigma_d = record()
        if sigma_d > peak:
            peak, strain_at_peak = sigma_d, e_a
        if loading_iterations % PROGRESS_EVERY_ITERATIONS < record_every:
            check_sample_intact(triax, r_max)
            progress("loading it %d: axial strain %.5f, sigma_d %.3f MPa (peak %.3f)"
                     % (loading_iterations, e_a, sigma_d, peak))
        if loading_iterations > MIN_LOADING_ITERATIONS_BEFORE_STOP and sigma_d < drop_ratio * peak:
            stop_reason = "post_peak_drop"
        elif e_a > max_strain:
            stop_reason = "strain_limit"
        elif loading_iterations >= max_iterations:
            stop_reason = "iteration_limit"
    check_sample_intact(triax, r_max)
    loading_iterations = O.iter - iter_load0
    bonds_at_end = count_bonds()
    closing_velocity = (h0 - triax.height) / (loading_iterations * O.dt)
    progress("loading stopped (%s) after %d iterations: peak sigma_d %.3f MPa at axial strain"
             " %.5f; bonds %d; platen closing velocity %.4f m/s (asked %.4f)"
             % (stop_reason, loading_iterations, peak, strain_at_peak, bonds_at_end,
                closing_velocity, loading["platen_velocity_m_s"]))

    curves["diagnostics"] = {
        "spheres": n_spheres,
        "bonds_created": bonds_created,
        "bonds_at_loading_start": bonds_at_loading_start,
        "bonds_at_end": bonds_at_end,
        "bonded_coordination": 2.0 * bonds_created / n_spheres,
        "time_step_s": O.dt,
        "confinement_iterations": confinement_iterations,
        "confinement_converged": converged,
        "loading_iterations": loading_iterations,
        "stop_reason": stop_reason,
        "peak_deviatoric_stress_mpa": peak,
        "axial_strain_at_peak": strain_at_peak,
        "packing_cache_hit": cache_hit,
        "packing_seconds": packing_seconds,
        "wall_seconds": time.time() - t_start,
        "cpu_seconds": time.process_time(),
        "yade_version": yade.config.version,
    }
    return curves


def main(argv, load=None, run=None):
    """INPUT.json to OUTPUT.json through `load` and `run` (this script's own by default) with the exit codes of
    the module docstring."""
    load, run = load or load_input, run or run_test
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


if __name__ == "__main__":
    sys.exit(main(sys.argv))
