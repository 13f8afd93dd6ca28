"""Triaxial compression test of a bonded-particle rock sample (Yade, JCFpm).

Usage (never through the ``yade`` launcher, which opens network ports)::

    OMP_NUM_THREADS=1 /usr/bin/python3 yade_scripts/triaxial.py INPUT.json OUTPUT.json

Protocol (thesis section 3.2 / appendix B, corrected so that bonds survive);
steps 1 and 2 are ``common.py``'s, shared with ``brazilian.py``:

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

import json
import math
import os
import sys

# Its own folder first: the shared setup (and through it Yade, with one OpenMP thread) is common.py.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from checkpoint import Checkpoint, checkpoint_settings, engine  # noqa: E402
from common import (  # noqa: E402
    MICROPARAMETER_KEYS,
    PROGRESS_EVERY_ITERATIONS,
    SAMPLE_KEYS,
    BadInput,
    O,
    SimulationFailed,
    TriaxialStressController,
    advance,
    bond,
    build_scene,
    count_bonds,
    main,
    progress,
    read_input,
    utils,
    yade,
)
from packing import get_packing  # noqa: E402

# ---------------------------------------------------------------- constants
# Isotropic confinement (thesis stability rule).
STABILITY_TOLERANCE = 1e-3       # on unbalancedForce and on relative mean stress error [-]
CONFINEMENT_CHUNK_ITERATIONS = 100
MAX_CONFINEMENT_ITERATIONS = 200000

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

REQUIRED_KEYS = {
    "microparameters": MICROPARAMETER_KEYS,
    "sample": SAMPLE_KEYS,
    "loading": ["platen_velocity_m_s", "max_axial_strain", "record_every_iterations",
                "max_iterations"],
}


# ------------------------------------------------------------------- input
def load_input(path):
    cfg = read_input(path, REQUIRED_KEYS, ("confining_pressure_pa", "packing_cache_dir"))
    if not cfg["confining_pressure_pa"] >= 0:
        raise BadInput("confining_pressure_pa must be >= 0 (0 is unconfined compression)")
    return cfg


# ------------------------------------------------------------------- model
def axis_stress(triax, axis):
    """Mean compressive (positive) normal stress of the two walls of an axis [Pa]."""
    a, b = STRESS_INDEX[axis]
    k = AXIS_COMPONENT[axis]
    return -(triax.stress(a)[k] + triax.stress(b)[k]) / 2.0


def park_the_sides(triax, r_max):
    """Unconfined compression: move the four side walls away and return a gauge of the lateral strains.

    Side walls held at zero stress by the controller run away from the sample
    (measured: an apparent dilation of 1 % at 0.05 % axial strain), so they
    are parked out of reach and the lateral strains are read, as a lab's
    gauges do, from the spheres on the side faces (``lateral_strains``). The
    gauge is plain data, so that a checkpoint keeps it: per side axis, each
    face's spheres as [id, starting coordinate] and the sample's size.
    """
    triax.stressMask = 0b000
    triax.goal1 = triax.goal3 = 0.0  # strain-controlled at zero rate: the parked walls stay put
    spheres = [b for b in O.bodies if b.dynamic]
    gauge = {}
    for axis in "xz":
        k = AXIS_COMPONENT[axis]
        low = min(b.state.pos[k] - b.shape.radius for b in spheres)
        high = max(b.state.pos[k] + b.shape.radius for b in spheres)
        gauge[axis] = {
            "low": [[b.id, b.state.pos[k]] for b in spheres if b.state.pos[k] - b.shape.radius < low + r_max],
            "high": [[b.id, b.state.pos[k]] for b in spheres if b.state.pos[k] + b.shape.radius > high - r_max],
            "size": high - low}
    park = SIDE_WALL_PARKING_IN_RADII * r_max
    for wall_id, k, away in ((triax.wall_left_id, 0, -park), (triax.wall_right_id, 0, park),
                             (triax.wall_back_id, 2, -park), (triax.wall_front_id, 2, park)):
        position = O.bodies[wall_id].state.pos  # a copy: assign it back
        position[k] += away
        O.bodies[wall_id].state.pos = position
    return gauge


def lateral_strains(gauge):
    """(e_x, e_z) of the side faces' spheres since the gauge was set, compression positive."""
    def face_mean(face, k):
        return sum(O.bodies[i].state.pos[k] - start for i, start in face) / len(face)

    return tuple(-(face_mean(gauge[axis]["high"], AXIS_COMPONENT[axis])
                   - face_mean(gauge[axis]["low"], AXIS_COMPONENT[axis])) / gauge[axis]["size"]
                 for axis in "xz")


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


# -------------------------------------------------------------- simulation
def run_test(cfg):
    """The test, from its input or from its checkpoint's last save. Everything the phases after the bonding
    read is in `run`, plain data, which each save keeps with the scene."""
    sigma3 = float(cfg["confining_pressure_pa"])
    sample, loading = cfg["sample"], cfg["loading"]
    checkpoint_path, every_sphere_iterations = checkpoint_settings(cfg)
    checkpoint = Checkpoint(checkpoint_path, every_sphere_iterations)
    run = checkpoint.load()
    if run is None:
        spheres, cache_hit, packing_seconds, packing_cpu_seconds = get_packing(sample, cfg["packing_cache_dir"],
                                                                               every_sphere_iterations)
        _, sphere_aabb, sphere_geom, r_max = build_scene(cfg, spheres)
        n_spheres = len(spheres)
        progress("packing: %d spheres, mean radius %.4g m, cache %s, %.1f s; dt = %.3e s"
                 % (n_spheres, sum(r for _, r in spheres) / n_spheres,
                    "hit" if cache_hit else "miss", packing_seconds, O.dt))
        checkpoint.start(n_spheres)
        run = {"phase": "confinement", "spheres": n_spheres, "r_max": r_max, "packing_cache_hit": cache_hit,
               "packing_seconds": packing_seconds, "packing_cpu_seconds": packing_cpu_seconds,
               "bonds_created": bond(sphere_aabb, sphere_geom, n_spheres),
               "iter0": O.iter}
        # The bonding step's interaction ranges, set back to 1, are part of the scene a save keeps.
    r_max = run["r_max"]

    def save_if_due():
        return checkpoint.save_if_due(lambda: run)

    try:
        if run["phase"] == "confinement":
            confine(sigma3, r_max, run, save_if_due)
            start_loading(engine(TriaxialStressController), sigma3, r_max, run, loading)
        else:
            for point in zip(*(run["curves"][name] for name in CURVE_NAMES), strict=True):
                print(STREAM_PREFIX + json.dumps(point), flush=True)  # the stream's readers see the whole curve
        load(sigma3, r_max, run, loading, save_if_due)
    except SimulationFailed:
        checkpoint.clear()  # the same run would fail the same way from its save
        raise

    curves = run["curves"]
    curves["diagnostics"] = {
        "spheres": run["spheres"],
        "bonds_created": run["bonds_created"],
        "bonds_at_loading_start": run["bonds_at_loading_start"],
        "bonds_at_end": run["bonds_at_end"],
        "bonded_coordination": 2.0 * run["bonds_created"] / run["spheres"],
        "time_step_s": O.dt,
        "confinement_iterations": run["confinement_iterations"],
        "confinement_converged": run["confinement_converged"],
        "loading_iterations": run["loading_iterations"],
        "stop_reason": run["stop_reason"],
        "peak_deviatoric_stress_mpa": run["peak"],
        "axial_strain_at_peak": run["strain_at_peak"],
        "packing_cache_hit": run["packing_cache_hit"],
        "packing_seconds": run["packing_seconds"],
        # A save from before this field had none: None says "not measured", not "no build".
        "packing_cpu_seconds": run.get("packing_cpu_seconds"),
        "wall_seconds": checkpoint.wall_seconds(),
        "cpu_seconds": checkpoint.cpu_seconds(),
        "yade_version": yade.config.version,
        **checkpoint.diagnostics(),
    }
    checkpoint.clear()
    return curves


CURVE_NAMES = ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain", "lateral_strain")


def confine(sigma3, r_max, run, save_if_due):
    """Isotropic confinement by the six walls, from iteration ``run["iter0"]``.  An unconfined (UCS) test has
    nothing to confine: the bonds are stress-free and the sample at rest."""
    triax = engine(TriaxialStressController)
    triax.stressMask = 0b111
    triax.goal1 = triax.goal2 = triax.goal3 = -sigma3
    iter0 = run["iter0"]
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
        if not converged and save_if_due():
            triax = engine(TriaxialStressController)
    check_sample_intact(triax, r_max)
    bonds = count_bonds()
    run.update(confinement_iterations=O.iter - iter0, confinement_converged=converged, bonds_at_loading_start=bonds)
    progress("confinement %s after %d iterations: sigma_x %.4f, sigma_y %.4f, sigma_z %.4f MPa;"
             " bonds %d (%.1f %% of created)"
             % ("converged" if converged else "NOT converged", O.iter - iter0,
                axis_stress(triax, "x") / 1e6, axis_stress(triax, "y") / 1e6,
                axis_stress(triax, "z") / 1e6, bonds, 100.0 * bonds / max(run["bonds_created"], 1)))


def start_loading(triax, sigma3, r_max, run, loading):
    """Set up the axial loading: y strain-controlled, x and z held at sigma3 (parked, with a gauge of the side
    faces, in a UCS test); record its first point.

    The controller's strain-controlled goal is a strain *rate*: each y wall
    moves at 0.5*goal2*height, so the platens close at goal2*height.  With
    goal2 = -v/H0 the sample shortens at v (thesis: rate = v/H).
    """
    run.update(phase="loading", h0=triax.height, w0=triax.width, d0=triax.depth, iter_load0=O.iter,
               curves={name: [] for name in CURVE_NAMES}, peak=-math.inf, strain_at_peak=0.0)
    if sigma3 == 0.0:
        run["side_gauge"] = park_the_sides(triax, r_max)
    else:
        triax.stressMask = 0b101
        triax.goal1 = triax.goal3 = -sigma3
    triax.goal2 = -loading["platen_velocity_m_s"] / run["h0"]
    record(triax, sigma3, run)  # strain 0 (sigma_d ~ 0 after the isotropic phase)


def record(triax, sigma3, run):
    """Append the current point to the curves and stream it; (axial strain, sigma_d MPa)."""
    h0, w0, d0 = run["h0"], run["w0"], run["d0"]
    e_a = (h0 - triax.height) / h0
    if sigma3 == 0.0:
        e_x, e_z = lateral_strains(run["side_gauge"])
        sigma_d = platen_force(triax) / (w0 * d0) / 1e6
    else:
        e_x = (w0 - triax.width) / w0
        e_z = (d0 - triax.depth) / d0
        sigma_d = (axis_stress(triax, "y") - sigma3) / 1e6
    point = (e_a, sigma_d, e_a + e_x + e_z, (e_x + e_z) / 2.0)
    if not all(math.isfinite(v) for v in point):
        raise SimulationFailed("non-finite record at loading iteration %d: %r"
                               % (O.iter - run["iter_load0"], point))
    for name, v in zip(CURVE_NAMES, point, strict=True):
        run["curves"][name].append(v)
    print(STREAM_PREFIX + json.dumps(point), flush=True)
    return e_a, sigma_d


def load(sigma3, r_max, run, loading, save_if_due):
    """Load until the post-peak drop, the strain limit or the iteration limit (loading phase only), recording
    every ``record_every_iterations`` steps."""
    triax = engine(TriaxialStressController)
    record_every = int(loading["record_every_iterations"])
    max_iterations = int(loading["max_iterations"])
    max_strain = float(loading["max_axial_strain"])
    drop_ratio = POST_PEAK_RATIO_LOW_CONFINEMENT if sigma3 <= LOW_CONFINEMENT_PA else POST_PEAK_RATIO
    iter_load0 = run["iter_load0"]
    stop_reason = None
    while stop_reason is None:
        advance(record_every)
        loading_iterations = O.iter - iter_load0
        e_a, sigma_d = record(triax, sigma3, run)
        if sigma_d > run["peak"]:
            run["peak"], run["strain_at_peak"] = sigma_d, e_a
        if loading_iterations % PROGRESS_EVERY_ITERATIONS < record_every:
            check_sample_intact(triax, r_max)
            progress("loading it %d: axial strain %.5f, sigma_d %.3f MPa (peak %.3f)"
                     % (loading_iterations, e_a, sigma_d, run["peak"]))
        if loading_iterations > MIN_LOADING_ITERATIONS_BEFORE_STOP and sigma_d < drop_ratio * run["peak"]:
            stop_reason = "post_peak_drop"
        elif e_a > max_strain:
            stop_reason = "strain_limit"
        elif loading_iterations >= max_iterations:
            stop_reason = "iteration_limit"
        elif save_if_due():
            triax = engine(TriaxialStressController)
    check_sample_intact(triax, r_max)
    loading_iterations = O.iter - iter_load0
    run.update(loading_iterations=loading_iterations, stop_reason=stop_reason, bonds_at_end=count_bonds())
    closing_velocity = (run["h0"] - triax.height) / (loading_iterations * O.dt)
    progress("loading stopped (%s) after %d iterations: peak sigma_d %.3f MPa at axial strain"
             " %.5f; bonds %d; platen closing velocity %.4f m/s (asked %.4f)"
             % (stop_reason, loading_iterations, run["peak"], run["strain_at_peak"], run["bonds_at_end"],
                closing_velocity, loading["platen_velocity_m_s"]))


if __name__ == "__main__":
    sys.exit(main(sys.argv, load_input, run_test))
