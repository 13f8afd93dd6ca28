"""Brazilian (indirect tensile) test of a bonded-particle rock disc (Yade, JCFpm).

Usage (never through the ``yade`` launcher, which opens network ports)::

    OMP_NUM_THREADS=1 /usr/bin/python3 yade_scripts/brazilian.py INPUT.json OUTPUT.json

A sibling of ``triaxial.py``, whose packing cache, material, bonding and
helpers it shares (``common.py``):

1. the dense walled packing of the box (0,0,0)-(D, T, D) (``packing.get_packing``
   with width_m = D, height_m = T; cached on disk); the spheres lying wholly
   in the cylinder sqrt(x'^2 + z'^2) <= (D/2)/cos(alpha) around the box
   centre (axis y) are kept: a flattened Brazilian disc of thickness T whose
   two loaded flats, D apart, are the packing's flat wall layers over a
   loading arc 2*alpha (LOADING_FLAT_HALF_ANGLE_DEG; see there why);
2. JCFpm material, two frictionless rigid platens (the x walls of
   ``common.build_scene``, touching the disc's extreme spheres) and one step
   with interaction range gamma that creates the stress-free bonds, then
   both detection factors back to 1;
3. diametral loading along x: each platen moves towards the centre at
   v/2, so that they close at ``platen_velocity_m_s``; recorded every
   ``record_every_iterations`` steps until the force falls below
   POST_PEAK_DROP_RATIO of its peak, the diametral strain limit
   (``max_diametral_strain``: closing displacement / D) or the iteration limit.

The tensile strength is sigma_t = 2 P_peak / (pi D T), with D the disc's
actual extent along the loading axis (the initial platen gap, between the
flats: extreme sphere surfaces in x, width_m within 0.03 %) and T its actual
thickness (extreme sphere surfaces in y).  The rim's circle has diameter
D/cos(alpha), 3.5 % more; the flattened-disc correction factor of Wang et
al. (0.91 at 2*alpha = 30 degrees) is not applied.

Input JSON: ``microparameters`` and ``sample`` as triaxial.py's;
``loading``: platen_velocity_m_s, max_diametral_strain,
record_every_iterations, max_iterations (loading phase); ``packing_cache_dir``.

Everything written to OUTPUT.json is compression positive: the platens'
closing displacement and their mean compressive x force.

Exit codes: 0 success, 1 unexpected error, 2 bad input, 3 the simulation
produced NaN/inf or the sample exploded.  OUTPUT.json is written (atomically)
only on success.
"""

import math
import os
import sys
import time

# Its own folder first: the shared setup (and through it Yade, with one OpenMP thread) is common.py.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from checkpoint import checkpoint_settings  # noqa: E402
from common import (  # noqa: E402
    MICROPARAMETER_KEYS,
    PROGRESS_EVERY_ITERATIONS,
    SAMPLE_KEYS,
    BadInput,
    O,
    SimulationFailed,
    advance,
    bond,
    build_scene,
    main,
    progress,
    read_input,
    yade,
)
from packing import get_packing  # noqa: E402
from yade.wrapper import JCFpmPhys, TriaxialStressController  # noqa: E402

# ---------------------------------------------------------------- constants
# Stop rule for a brittle test: no post-peak stop before this many loading
# iterations; then stop when the force falls below this fraction of its peak.
MIN_LOADING_ITERATIONS_BEFORE_STOP = 1000  # the peak comes after ~2000 at the defaults
POST_PEAK_DROP_RATIO = 0.5

# Geometry: a flattened Brazilian disc.  A full disc touches a flat platen
# with one sphere: frictionless, the two contacts' offset spins the disc and
# the force falls before any bond breaks (measured).  Cut from the walled
# packing with centres within D/2 it keeps the wall layer over
# |z'| < sqrt(2 R r): a 60-degree flat, i.e. a compression test (measured:
# sigma_t 12.9 MPa for t = 4.5 MPa, broken bonds spread evenly).  Here the
# disc's radius is (D/2)/cos(alpha), so that its flats on the x walls (the
# platens) span a loading arc 2*alpha (thesis-free choice; the flattened
# Brazilian disc of Wang et al. 2004 uses 2*alpha = 20 to 30 degrees).
# The disc needs D >= ~9 mean sphere diameters (15 mm at r = 0.8 mm, ~290
# spheres): at D = 10 mm (~75 spheres) a flat rests on 3 spheres; one breaks
# loose, the disc tilts onto one sphere and the force halves with 6 bonds broken
# (seed 1: sigma_t 2.0 MPa; seeds 2, 3: 4.8, 5.1 MPa, at t = 4.5 MPa).
LOADING_FLAT_HALF_ANGLE_DEG = 15.0

# Splitting measure: the share of broken bonds whose midpoint lies within
# |z'| < D * this (a band around the loaded diameter), against the band's
# share of the disc's area (of a full disc of diameter D) and of the bonds.
CENTRAL_BAND_HALF_WIDTH_OVER_D = 1.0 / 6.0

# Explosion check: a sphere further than this many disc diameters outside
# the disc's initial bounding box (x: outside the current platens).  Not
# triaxial's 2 radii: at failure, spheres crushed under a platen are shot out
# sideways (measured: 2.2 mm past the face within 5000 steps, D = 20 mm, t = 9 MPa).
ESCAPE_DISTANCE_IN_DIAMETERS = 1.0

# common.build_scene's walls: ids 0..5 = min/max x, y, z.  The x walls are
# the platens; the others are removed.
PLATEN_IDS = (0, 1)
OTHER_WALL_IDS = (2, 3, 4, 5)

LOADING_KEYS = ["platen_velocity_m_s", "max_diametral_strain", "record_every_iterations",
                "max_iterations"]
REQUIRED_KEYS = {
    "microparameters": MICROPARAMETER_KEYS,
    "sample": SAMPLE_KEYS,
    "loading": LOADING_KEYS,
}
POSITIVE_KEYS = [("sample", "width_m"), ("sample", "height_m"), ("sample", "mean_radius_m"),
                 ("loading", "platen_velocity_m_s"), ("loading", "max_diametral_strain"),
                 ("loading", "max_iterations")]


# ------------------------------------------------------------------- input
def load_input(path):
    return read_input(path, REQUIRED_KEYS, ("packing_cache_dir",), POSITIVE_KEYS)


# ------------------------------------------------------------------- model
def cut_disc(spheres, width):
    """The spheres of the box packing that lie wholly in the flattened disc.

    The disc (axis y, centred on the box) has radius (width/2)/cos(alpha):
    the box's walls cut it at x' = +-width/2 (and z' = +-width/2), leaving
    flat faces made of the packing's wall layer, 2*alpha wide.  Selecting by
    the whole sphere rather than its centre makes that width independent of
    the radii.
    """
    centre = width / 2.0
    radius = centre / math.cos(math.radians(LOADING_FLAT_HALF_ANGLE_DEG))
    return [(c, r) for c, r in spheres
            if math.hypot(c[0] - centre, c[2] - centre) + r <= radius]


def build_disc_scene(cfg, disc):
    """common.build_scene (materials, walls, spheres, bonding engines, dt)
    less the y and z walls and the stress controller: two fixed frictionless
    platens normal to x remain, on the disc's extreme spheres."""
    _, sphere_aabb, sphere_geom, _ = build_scene(cfg, disc)
    for i in OTHER_WALL_IDS:
        O.bodies.erase(i)
    O.engines = [e for e in O.engines if not isinstance(e, TriaxialStressController)]
    return sphere_aabb, sphere_geom


def bonded_pairs():
    return {(i.id1, i.id2) for i in O.interactions
            if i.isReal and isinstance(i.phys, JCFpmPhys) and i.phys.isCohesive}


def band_area_fraction(half_width_over_radius):
    """Share of a disc's area within |z| < h of a diameter, h = this * R."""
    a = half_width_over_radius
    return 2.0 * (a * math.sqrt(1.0 - a * a) + math.asin(a)) / math.pi


def platen_gap():
    return O.bodies[PLATEN_IDS[1]].state.pos[0] - O.bodies[PLATEN_IDS[0]].state.pos[0]


def platen_force():
    """Mean compressive x force of the two platens [N] (the spheres push the
    min-x platen towards -x, the max-x platen towards +x)."""
    return (-O.forces.f(PLATEN_IDS[0])[0] + O.forces.f(PLATEN_IDS[1])[0]) / 2.0


def platen_contacts():
    """How many spheres touch each platen."""
    return [sum(1 for i in O.bodies[p].intrs() if i.isReal) for p in PLATEN_IDS]


def check_disc_intact(box_lo, box_hi, margin):
    """Raise SimulationFailed on non-finite state or spheres leaving the
    disc's initial bounding box (x: the current platens) by more than margin."""
    lo, hi = list(box_lo), list(box_hi)
    lo[0] = O.bodies[PLATEN_IDS[0]].state.pos[0]
    hi[0] = O.bodies[PLATEN_IDS[1]].state.pos[0]
    if not all(math.isfinite(v) for v in lo + hi):
        raise SimulationFailed("non-finite platen position: %r" % (lo + hi))
    for b in O.bodies:
        if b.dynamic:
            p = b.state.pos
            if not all(math.isfinite(p[i]) and lo[i] - margin < p[i] < hi[i] + margin
                       for i in range(3)):
                raise SimulationFailed("sample exploded: sphere %d at %s left the disc"
                                       % (b.id, tuple(p)))


# -------------------------------------------------------------- simulation
def run_test(cfg):
    t_start = time.time()
    sample, loading = cfg["sample"], cfg["loading"]
    width = float(sample["width_m"])
    # A long packing build is checkpointed (checkpoint.Checkpoint); the disc's own loading, shorter, is not.
    spheres, cache_hit, packing_seconds, packing_cpu_seconds = get_packing(sample, cfg["packing_cache_dir"],
                                                                           checkpoint_settings(cfg)[1])
    disc = cut_disc(spheres, width)
    if len(disc) < 2:
        raise BadInput("the disc holds %d spheres: D is too small for mean_radius_m" % len(disc))
    sphere_aabb, sphere_geom = build_disc_scene(cfg, disc)
    n_spheres = len(disc)
    box_lo = [min(c[i] - r for c, r in disc) for i in range(3)]
    box_hi = [max(c[i] + r for c, r in disc) for i in range(3)]
    diameter = box_hi[0] - box_lo[0]   # = the initial platen gap
    thickness = box_hi[1] - box_lo[1]
    z_centre = width / 2.0
    progress("packing: %d spheres in the disc (of %d in the box), mean radius %.4g m, cache %s,"
             " %.1f s; disc D %.4g m x T %.4g m; dt = %.3e s"
             % (n_spheres, len(spheres), sum(r for _, r in disc) / n_spheres,
                "hit" if cache_hit else "miss", packing_seconds, diameter, thickness, O.dt))

    bonds_created = bond(sphere_aabb, sphere_geom, n_spheres)

    # --- diametral loading: each platen moves at v/2 towards the centre
    velocity = float(loading["platen_velocity_m_s"])
    O.bodies[PLATEN_IDS[0]].state.vel = (velocity / 2.0, 0, 0)
    O.bodies[PLATEN_IDS[1]].state.vel = (-velocity / 2.0, 0, 0)
    bonds_start = bonded_pairs()
    bonds_at_loading_start = len(bonds_start)
    band = CENTRAL_BAND_HALF_WIDTH_OVER_D * diameter

    def band_fraction(pairs):
        """Share of these bonds whose midpoint (current positions) is in the band."""
        if not pairs:
            return 0.0
        return sum(abs((O.bodies[a].state.pos[2] + O.bodies[b].state.pos[2]) / 2.0 - z_centre)
                   < band for a, b in pairs) / len(pairs)

    band_bond_fraction = band_fraction(bonds_start)
    gap0 = platen_gap()
    record_every = int(loading["record_every_iterations"])
    max_iterations = int(loading["max_iterations"])  # loading phase only
    max_displacement = float(loading["max_diametral_strain"]) * diameter
    margin = ESCAPE_DISTANCE_IN_DIAMETERS * diameter
    displacements_mm, forces_kn = [], []

    def record():
        displacement, force = gap0 - platen_gap(), platen_force()
        if not (math.isfinite(displacement) and math.isfinite(force)):
            raise SimulationFailed("non-finite record at loading iteration %d: %r"
                                   % (O.iter - iter_load0, (displacement, force)))
        displacements_mm.append(displacement * 1e3)
        forces_kn.append(force / 1e3)
        return displacement, force

    iter_load0 = O.iter
    record()  # displacement 0, force 0 (stress-free bonds, platens just touching)
    peak, displacement_at_peak, contacts_at_peak = 0.0, 0.0, [0, 0]
    stop_reason = None
    while stop_reason is None:
        advance(record_every)
        loading_iterations = O.iter - iter_load0
        displacement, force = record()
        if force > peak:
            peak, displacement_at_peak, contacts_at_peak = force, displacement, platen_contacts()
        if loading_iterations % PROGRESS_EVERY_ITERATIONS < record_every:
            check_disc_intact(box_lo, box_hi, margin)
            progress("loading it %d: displacement %.4g mm, force %.4g N (peak %.4g)"
                     % (loading_iterations, displacement * 1e3, force, peak))
        if loading_iterations > MIN_LOADING_ITERATIONS_BEFORE_STOP and peak > 0 \
                and force < POST_PEAK_DROP_RATIO * peak:
            stop_reason = "post_peak_drop"
        elif displacement > max_displacement:
            stop_reason = "displacement_limit"
        elif loading_iterations >= max_iterations:
            stop_reason = "iteration_limit"
    check_disc_intact(box_lo, box_hi, margin)
    loading_iterations = O.iter - iter_load0
    bonds_end = bonded_pairs()
    bonds_at_end = len(bonds_end)

    # --- splitting: where the broken bonds lie (midpoints, current positions)
    broken = bonds_start - bonds_end
    central_fraction = band_fraction(broken)
    tensile_strength = 2.0 * peak / (math.pi * diameter * thickness)
    closing_velocity = (gap0 - platen_gap()) / (loading_iterations * O.dt)
    progress("loading stopped (%s) after %d iterations: peak force %.4g N at %.4g mm,"
             " sigma_t %.4g MPa; bonds %d of %d, %.0f %% of the broken ones in the central band;"
             " platen closing velocity %.4g m/s (asked %.4g)"
             % (stop_reason, loading_iterations, peak, displacement_at_peak * 1e3,
                tensile_strength / 1e6, bonds_at_end, bonds_created, 100.0 * central_fraction,
                closing_velocity, velocity))

    return {
        "platen_displacement_mm": displacements_mm,
        "force_kn": forces_kn,
        "tensile_strength_mpa": tensile_strength / 1e6,
        "diagnostics": {
            "spheres": n_spheres,
            "bonds_created": bonds_created,
            "bonds_at_loading_start": bonds_at_loading_start,
            "bonds_at_end": bonds_at_end,
            "bonded_coordination": 2.0 * bonds_created / n_spheres,
            "time_step_s": O.dt,
            "loading_iterations": loading_iterations,
            "stop_reason": stop_reason,
            "peak_force_n": peak,
            "displacement_at_peak_mm": displacement_at_peak * 1e3,
            "disc_diameter_m": diameter,
            "disc_thickness_m": thickness,
            "platen_contacts_at_peak": contacts_at_peak,
            "broken_bonds": len(broken),
            "broken_bonds_central_fraction": central_fraction,
            "central_band_area_fraction": band_area_fraction(2.0 * CENTRAL_BAND_HALF_WIDTH_OVER_D),
            "central_band_bond_fraction": band_bond_fraction,
            "packing_cache_hit": cache_hit,
            "packing_seconds": packing_seconds,
            "packing_cpu_seconds": packing_cpu_seconds,
            "wall_seconds": time.time() - t_start,
            "cpu_seconds": time.process_time(),
            "yade_version": yade.config.version,
        },
    }


if __name__ == "__main__":
    sys.exit(main(sys.argv, load_input, run_test))
