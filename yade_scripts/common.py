"""What the demcal Yade scripts share: Yade itself, the JCFpm sample, its bonds, the input checks, the atomic output
and the exit codes (the packing and its cache: ``packing.py``; checkpoints: ``checkpoint.py``).

Imported by ``triaxial.py`` and ``brazilian.py`` (each puts its own folder on
``sys.path`` first) inside Debian's Python, never by the service.  A script
is ``main(sys.argv, load_input, run_test)``: INPUT.json to OUTPUT.json.

Exit codes: 0 success, 1 unexpected error, 2 bad input, 3 the simulation
produced NaN/inf or the sample exploded.  OUTPUT.json is written (atomically)
only on success.
"""

import json
import math
import os
import sys
import tempfile
import traceback

# Yade's OpenMP loops sum forces in thread order: one thread keeps the results
# bit-for-bit reproducible.  Must be set before Yade (libgomp) is loaded.
os.environ.setdefault("OMP_NUM_THREADS", "1")

YADE_PY_DIR = "/usr/lib/x86_64-linux-gnu/yade-double/py"
sys.path.insert(0, YADE_PY_DIR)

import yade  # noqa: E402
from yade import utils  # noqa: E402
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

# Time step: fixed fraction of the P-wave estimate.  GlobalStiffnessTimeStepper
# ignores the zero-force bonds of a freshly bonded sample, overestimates dt
# about 4x and breaks most bonds within a few hundred steps.
DT_SAFETY = 0.5                  # O.dt = DT_SAFETY * PWaveTimeStep() [-]

# Stress and strain of the controller are refreshed every step, so that each
# record is current (it costs 6 force look-ups per step).
STRESS_STRAIN_INTERVAL = 1

PROGRESS_EVERY_ITERATIONS = 5000  # stdout progress line (and explosion check) period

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
