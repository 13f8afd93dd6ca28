"""The simulations a worker can run: the compression test, and each test type's simulation of its own, by name.

`SIMULATIONS` maps a simulation's name (`demcal.labtests.SimulatedTest.simulation`: "brazilian") to its Yade
script, the builder of the JSON document the script reads, and how its output document becomes the model's
specimen (the type's `read_output`). A test type with a simulation of its own adds one entry here beside its
script in `yade_scripts/` (docs/extending.md). The compression test at σ3 is not an entry: every calibration runs
it, and it streams its points for early stopping (`simulation_input`, `yade_scripts/triaxial.py`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

from demcal.labtests import BrazilianTest, SimulatedTest
from demcal.parameters import to_simulator_microparameters
from demcal.presets import BrazilianProtocol, LoadingProtocol, SampleGeometry

YADE_SCRIPTS = Path(__file__).resolve().parent.parent / "yade_scripts"
TRIAXIAL_SCRIPT = YADE_SCRIPTS / "triaxial.py"
BRAZILIAN_SCRIPT = YADE_SCRIPTS / "brazilian.py"

InputBuilder = Callable[[Mapping[str, float], SampleGeometry, LoadingProtocol, Path], dict]
"""(microparameters, the sample, the compression test's loading, the packing cache) to the script's input."""


@dataclass(frozen=True)
class Simulation:
    """A simulation of its own: the script Debian's Python runs as `script input.json output.json`, its input, and
    how its output is read (an error of ValueError, KeyError or TypeError: the run fails with it)."""

    script: Path
    input: InputBuilder
    read: Callable[[dict], SimulatedTest]


def sample_input(sample: SampleGeometry, protocol: LoadingProtocol) -> dict:
    """The sample's part of a script's input, in SI units."""
    return {
        "width_m": sample.width_mm * 1e-3,
        "height_m": sample.height_mm * 1e-3,
        "mean_radius_m": sample.mean_radius_mm * 1e-3,
        "radius_fuzz": sample.radius_fuzz,
        "density_kg_m3": protocol.density_kg_m3,
        "interaction_range": protocol.interaction_range,
        "packing_seed": sample.packing_seed,
    }


def simulation_input(
    microparameters: Mapping[str, float],
    confining_pressure_mpa: float,
    sample: SampleGeometry,
    protocol: LoadingProtocol,
    packing_cache_dir: Path,
) -> dict:
    """The JSON document `yade_scripts/triaxial.py` reads, in SI units."""
    return {
        "confining_pressure_pa": confining_pressure_mpa * 1e6,
        "microparameters": to_simulator_microparameters(microparameters),
        "sample": sample_input(sample, protocol),
        "loading": {
            "platen_velocity_m_s": protocol.platen_velocity_m_s,
            "max_axial_strain": protocol.max_axial_strain,
            "record_every_iterations": protocol.record_every_iterations,
            "max_iterations": protocol.max_iterations,
        },
        "packing_cache_dir": str(packing_cache_dir),
    }


def brazilian_input(
    microparameters: Mapping[str, float],
    sample: SampleGeometry,
    protocol: LoadingProtocol,
    brazilian: BrazilianProtocol,
    packing_cache_dir: Path,
) -> dict:
    """The JSON document `yade_scripts/brazilian.py` reads, in SI units: the disc of `sample`'s material."""
    return {
        "microparameters": to_simulator_microparameters(microparameters),
        "sample": sample_input(sample.brazilian_disc(brazilian), protocol),
        "loading": {
            "platen_velocity_m_s": brazilian.platen_velocity_m_s,
            "max_diametral_strain": brazilian.max_diametral_strain,
            "record_every_iterations": brazilian.record_every_iterations,
            "max_iterations": brazilian.max_iterations,
        },
        "packing_cache_dir": str(packing_cache_dir),
    }


def brazilian_simulation(protocol: BrazilianProtocol = BrazilianProtocol()) -> Simulation:
    """The Brazilian disc under `protocol`."""
    return Simulation(BRAZILIAN_SCRIPT,
                      lambda microparameters, sample, loading, packings:
                      brazilian_input(microparameters, sample, loading, protocol, packings),
                      BrazilianTest.read_output)


SIMULATIONS: dict[str, Simulation] = {
    BrazilianTest.simulation: brazilian_simulation(),
}
